"""Progress bars for long host-side loops (time steps of a transit, fit iterations, sweeps): a
tqdm bar on stderr, shown only when stderr is a terminal unless asked for; callers that get
``None`` show nothing."""

import sys
import typing


@typing.final
class ProgressBar:
    """``bar(done, total=None, **postfix)``: move the bar to ``done`` units; ``close()`` at the end."""

    def __init__(self, *, unit: str, desc: str = "", total: int | None = None):
        from tqdm import tqdm

        self._bar = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=False)

    def __call__(self, done: int, total: int | None = None, **postfix) -> None:
        if total is not None and self._bar.total != total:
            self._bar.total = total  # a bound (e.g. the step limit) that the caller knows only now
        if postfix:
            self._bar.set_postfix(refresh=False, **postfix)
        self._bar.update(max(int(done) - self._bar.n, 0))

    def close(self) -> None:
        self._bar.close()


def progress_bar(*, unit: str, desc: str = "", total: int | None = None, enabled: bool | None = None):
    """A ``ProgressBar``, or ``None`` when ``enabled`` is False (default: stderr is a terminal)."""
    enabled = sys.stderr.isatty() if enabled is None else enabled
    return ProgressBar(unit=unit, desc=desc, total=total) if enabled else None
