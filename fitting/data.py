"""Force curves: the data model, loaders (CSV; instrument files, see ``fitting.instruments``)
and the preprocessing of raw AFM curves (baseline tilt and offset, contact point, unit
conversion).

- ``load_curves(path)``: every curve of an instrument file as a ``Curve``: its segments in the
  order recorded, each of a kind in ``SEGMENT_KINDS`` (pause, approach, hold_height, hold_force,
  retract), the spring constant, the probe geometry where the file records it, and whether
  the probe was already in contact at the first approach point;
- ``inspect_files(paths)`` / ``format_inspection(records)``: what each file holds, as JSON-ready
  records and as a table (``jaxcell inspect``);
- ``preprocess`` / ``preprocess_curve`` / ``load_afm``: baseline, contact point (a noise
  threshold or a fitted baseline + power law) and deflection correction, giving a ForceCurve
  of depth from contact.

A file that gives no curve raises ``DataError`` (a ValueError): the file name and the reason,
one line. Units: s, um, pN (spring constants in N/m; 1 N/m = 1e6 pN/um). File formats live
here, at the edge; the jaxcell core never imports them.
"""

import dataclasses
import itertools
import os

import numpy as np

from jaxcell import ParameterError
from jaxcell.atomic import write_text_atomic

COLUMNS = ("time_s", "depth_um", "force_pN")
SEGMENT_KINDS = ("pause", "approach", "hold_height", "hold_force", "retract")


class DataError(ValueError):
    """A file that gives no force curve, or a curve that lacks what is asked of it. The message
    is one line: the file name and the reason (e.g. "x.txt: spring constant not recorded: give
    --spring-constant (N/m)")."""


@dataclasses.dataclass(frozen=True)
class ForceCurve:
    """One force-depth curve: time (s, strictly increasing), probe depth from first contact
    (um), force on the probe (pN), and metadata (probe geometry, cell radius, speed, source)."""

    time_s: np.ndarray
    depth_um: np.ndarray
    force_pN: np.ndarray
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        for name in COLUMNS:
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        validate(self.time_s, self.depth_um, self.force_pN, source=self.meta.get("source", "curve"))

    def __len__(self):
        return self.time_s.size

    def downsampled(self, n: int) -> "ForceCurve":
        """``n`` points by linear interpolation (for fitting): evenly spaced in time, or, for a
        curve of several segments (``meta["segment_starts_s"]``, s from the first point), evenly
        within each segment with each segment's start among them (the corners of the probe's
        program kept) and each segment given a share of the points that is half its share of
        the time and half an equal share (a short approach before a long hold keeps its shape)."""
        t = _sample_times(self.time_s[0], self.time_s[-1], int(n), segment_starts(self.meta))
        return ForceCurve(t, np.interp(t, self.time_s, self.depth_um), np.interp(t, self.time_s, self.force_pN), dict(self.meta))


def segment_starts(meta: dict) -> list:
    """The segment start times (s from a curve's first point) recorded in ``meta`` (a list, or
    the space-separated text a CSV's ``# segment_starts_s:`` line holds; a single number
    reads back from a CSV as a float); [] if none."""
    value = meta.get("segment_starts_s")
    if value is None or value == "":
        return []
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, str):
        return [float(v) for v in value.split()]
    return [float(v) for v in value]


def _sample_times(t0, t1, n, starts):
    inner = sorted(t0 + s for s in starts if 0.0 < s < t1 - t0)
    if not inner or n < 2 * (len(inner) + 1):
        return np.linspace(t0, t1, n)
    bounds = np.array([t0, *inner, t1])
    share = 0.5 * np.diff(bounds) / (t1 - t0) + 0.5 / (bounds.size - 1)
    gaps = np.maximum(1, np.round((n - 1) * share).astype(int))
    while gaps.sum() != n - 1:  # round-off of the shares: take from or give to the largest
        gaps[int(np.argmax(gaps))] += 1 if gaps.sum() < n - 1 else -1
    pieces = [np.linspace(a, b, g + 1)[:-1] for a, b, g in zip(bounds[:-1], bounds[1:], gaps)]
    return np.concatenate(pieces + [[t1]])


def validate(time_s, depth_um, force_pN, *, source="curve"):
    """Raise ParameterError naming the column, the value and what is expected."""
    n = len(time_s)
    if n < 3:
        raise ParameterError(f"{source}: {n} rows; a force curve needs at least 3")
    for name, col in zip(COLUMNS, (time_s, depth_um, force_pN)):
        if len(col) != n:
            raise ParameterError(f"{source}: column {name} has {len(col)} values, time_s has {n}")
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise ParameterError(f"{source}: column {name} is not finite at row {int(bad[0])} (value {col[bad[0]]})")
    steps = np.diff(time_s)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise ParameterError(f"{source}: time_s must increase strictly; row {i + 1} has {time_s[i + 1]} s after {time_s[i]} s")
    d = float(np.max(np.abs(depth_um)))
    if d > 100.0 or 0.0 < d < 1e-4:
        hint = "metres or nanometres?" if d < 1e-4 else "nanometres?"
        raise ParameterError(f"{source}: depth_um reaches {d:.3g}; expected um in (1e-4, 100] ({hint})")
    f = float(np.max(np.abs(force_pN)))
    if f > 1e7 or 0.0 < f < 1e-3:
        hint = "newtons or nanonewtons?" if f < 1e-3 else "femtonewtons?"
        raise ParameterError(f"{source}: force_pN reaches {f:.3g}; expected pN in (1e-3, 1e7] ({hint})")


def _meta_value(text):
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        return text


def load_csv(path) -> ForceCurve:
    """A CSV with columns ``time_s,depth_um,force_pN`` (any order, a header row) and ``#`` lines
    of metadata ``# key: value`` (e.g. ``# probe: sphere``, ``# probe_radius_um: 2.5``,
    ``# cell_radius_um: 4``, ``# speed_um_per_s: 5.1``)."""
    path = os.fspath(path)
    meta, rows, header = {"source": os.path.basename(path)}, [], None
    with open(path) as f:
        for line_no, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            if line.startswith("#"):
                key, sep, value = line[1:].partition(":")
                if not sep:
                    key, sep, value = line[1:].partition("=")
                if sep:
                    meta[key.strip()] = _meta_value(value)
                continue
            cells = [c.strip() for c in line.split(",")]
            if header is None:
                header = cells
                missing = [c for c in COLUMNS if c not in header]
                if missing:
                    raise ParameterError(f"{meta['source']}: missing column(s) {', '.join(missing)}; the header is {line!r}")
                continue
            if len(cells) != len(header):
                raise ParameterError(f"{meta['source']}: line {line_no} has {len(cells)} fields, the header has {len(header)}")
            try:
                rows.append([float(cells[header.index(c)]) for c in COLUMNS])
            except ValueError:
                raise ParameterError(f"{meta['source']}: line {line_no} is not numeric: {line!r}")
    if header is None:
        raise ParameterError(f"{meta['source']}: no header row with {', '.join(COLUMNS)}")
    data = np.asarray(rows, dtype=float).reshape(-1, 3)
    return ForceCurve(data[:, 0], data[:, 1], data[:, 2], meta)


def write_csv(curve: ForceCurve, path) -> None:
    """Write ``curve`` atomically (a temporary file renamed into place)."""
    path = os.fspath(path)
    lines = [f"# {k}: {v}" for k, v in curve.meta.items()] + [",".join(COLUMNS)]
    lines += [f"{t:.10g},{d:.10g},{f:.10g}" for t, d, f in zip(curve.time_s, curve.depth_um, curve.force_pN)]
    write_text_atomic(path, "\n".join(lines) + "\n")


# ----------------------------------------------------------------------------- segments and curves


@dataclasses.dataclass(frozen=True)
class Segment:
    """One segment of a recorded curve: its ``kind`` (one of ``SEGMENT_KINDS``), time (s from
    the start of the curve), piezo height (um, decreasing towards the sample) and force (pN, as
    recorded: no baseline removed). ``classified_by``: "metadata" (the file's segment headers)
    or "data" (height and force changes over the segment). ``speed_um_per_s`` and
    ``setpoint_pN``: as recorded by the instrument, else None."""

    kind: str
    time_s: np.ndarray
    height_um: np.ndarray
    force_pN: np.ndarray
    classified_by: str = "data"
    speed_um_per_s: float | None = None
    setpoint_pN: float | None = None

    @property
    def points(self) -> int:
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Time covered, counting the last sample's interval."""
        t = self.time_s
        if t.size < 2:
            return 0.0
        return float(t[-1] - t[0] + (t[-1] - t[0]) / (t.size - 1))

    @property
    def measured_speed_um_per_s(self) -> float:
        """Height travelled over the duration (um/s)."""
        d = self.duration_s
        return abs(float(self.height_um[-1] - self.height_um[0])) / d if d > 0 else 0.0


@dataclasses.dataclass(frozen=True)
class Curve:
    """Every segment of one curve of an instrument file, in recorded order, with the cantilever
    spring constant (N/m), the probe geometry where the file records it (a dict such as
    ``{"probe": "sphere", "probe_radius_um": 27.5}``, else None), the source file, the curve's
    index in it and its map position (um) and grid index where recorded.
    ``in_contact_at_start``: the force already rises at the first approach point (no baseline
    before contact); ``warnings`` says so in words."""

    segments: tuple
    spring_constant_N_per_m: float
    source: str
    path: str = ""
    index: int = 0
    position_um: tuple | None = None
    grid_index: tuple | None = None
    probe: dict | None = None
    in_contact_at_start: bool = False
    warnings: tuple = ()
    meta: dict = dataclasses.field(default_factory=dict)

    @property
    def spring_constant_pN_per_um(self) -> float:
        return self.spring_constant_N_per_m * 1e6

    @property
    def kinds(self) -> tuple:
        return tuple(s.kind for s in self.segments)

    def segment(self, kind, occurrence=0) -> Segment:
        """The ``occurrence``-th segment of ``kind``; DataError naming the file if there is none."""
        found = [s for s in self.segments if s.kind == kind]
        if len(found) <= occurrence:
            raise DataError(f"{self.source}: curve {self.index} has no {kind} segment (its segments: {', '.join(self.kinds)})")
        return found[occurrence]

    @property
    def baseline_pN(self) -> float:
        """Force before contact: the median over the first tenth of the approach (pN)."""
        a = next((s for s in self.segments if s.kind == "approach"), self.segments[0])
        return float(np.median(a.force_pN[: max(3, a.points // 10)]))


def _end_change(x, frac=0.1):
    """Change between the medians of the first and the last ``frac`` of ``x`` (noise averaged)."""
    m = max(1, int(frac * x.size))
    return float(np.median(x[-m:]) - np.median(x[:m]))


def _split_unlabelled(seg, height_range):
    """Split a segment the file does not label: at the deepest point when it goes down and back
    up (approach and retract in one), then a still head or tail (a pause or hold) off a ramp."""
    h = seg["height_um"]
    pieces = [seg]
    i = int(np.argmin(h))
    if h.size > 20 and h[0] - h[i] > 0.2 * height_range and h[-1] - h[i] > 0.2 * height_range:
        pieces = [_take(seg, slice(0, i + 1)), _take(seg, slice(i + 1, None))]
    out = []
    for p in pieces:
        hp = p["height_um"]
        n = hp.size
        if n < 20 or abs(hp[-1] - hp[0]) < 0.2 * height_range:
            out.append(p)
            continue
        tol = 0.005 * height_range
        least = max(10, int(0.03 * n))
        moved = np.flatnonzero(np.abs(hp - hp[0]) > tol)
        head = int(moved[0]) if moved.size else 0
        moved_end = np.flatnonzero(np.abs(hp - hp[-1]) > tol)
        tail = int(moved_end[-1]) + 1 if moved_end.size else n
        cuts = [0] + ([head] if head >= least else []) + ([tail] if n - tail >= least else []) + [n]
        out += [_take(p, slice(a, b)) for a, b in itertools.pairwise(cuts) if b > a]
    return out


def _take(seg, sel):
    return {**seg, "time_s": seg["time_s"][sel], "height_um": seg["height_um"][sel], "force_pN": seg["force_pN"][sel]}


def classify_segments(raw_segments) -> list:
    """Segments (dicts with ``time_s``, ``height_um``, ``force_pN`` and optional ``style``
    "extend" / "retract" / "pause" and ``control`` "height" / "force", as
    ``fitting.instruments`` readers give them) -> a list of ``Segment``.

    From the metadata where present: extend = approach, retract = retract, a pause before the
    first approach or after a retract = pause, a pause between them = hold_force or
    hold_height from its control type. Otherwise from the data, relative to the whole curve's
    height range and force range: a change of height over 20% of the range is a ramp (approach
    when the height decreases, retract when it increases); a still segment whose force sits
    more than 20% of the force range above the curve's lowest forces is a hold (at constant
    height when its relative height change is the smaller, else at constant force), a still
    segment at the baseline a pause. Unlabelled segments are first split at their deepest
    point and where a still part precedes or follows a ramp."""
    raw_segments = [s for s in raw_segments if np.asarray(s["time_s"]).size > 0]
    if not raw_segments:
        return []
    h_all = np.concatenate([s["height_um"] for s in raw_segments])
    f_all = np.concatenate([s["force_pN"] for s in raw_segments])
    h_range = max(float(np.percentile(h_all, 99.5) - np.percentile(h_all, 0.5)), 1e-12)
    f_low = float(np.percentile(f_all, 5))
    f_range = max(float(np.percentile(f_all, 99.5)) - f_low, 1e-12)
    pieces = []
    for s in raw_segments:
        pieces += _split_unlabelled(s, h_range) if s.get("style") is None else [s]
    out, seen_approach, seen_retract = [], False, False
    for s in pieces:
        h, f = s["height_um"], s["force_pN"]
        style, by = s.get("style"), "metadata"
        if style == "extend":
            kind = "approach"
        elif style == "retract":
            kind = "retract"
        elif style == "pause" and (not seen_approach or seen_retract):
            kind = "pause"
        elif style == "pause" and s.get("control") in ("height", "force"):
            kind = "hold_" + s["control"]
        else:
            by = "data" if style is None else "metadata+data"
            dh = _end_change(h, 0.03)
            if style is None and abs(dh) > 0.2 * h_range:
                kind = "approach" if dh < 0 else "retract"
            elif style == "pause" or float(np.median(f)) - f_low > 0.2 * f_range:
                rel_h = abs(_end_change(h)) / h_range
                rel_f = abs(_end_change(f)) / f_range
                kind = "hold_height" if rel_h <= rel_f else "hold_force"
            else:
                kind = "pause"
        seen_approach |= kind == "approach"
        seen_retract |= kind == "retract" and seen_approach
        out.append(Segment(kind, s["time_s"], h, f, by, s.get("speed_um_per_s"), s.get("setpoint_pN")))
    return out


def contact_at_start(height_um, force_pN) -> tuple:
    """(in contact, reason): whether an approach is already in contact at its first point.

    The test: over the first fifth of the height travelled, the force rises at more than 0.3
    of the approach's mean rate (total rise over total travel) and by more than five noise
    levels (noise from successive differences). A free baseline, even tilted, rises far slower
    than the contact part (0.18 of the mean rate at most in the files of ../shared/data); a
    Hertz contact from the first point rises at 0.45 of the mean rate there, a linear one at 1."""
    h, f = np.asarray(height_um, dtype=float), np.asarray(force_pN, dtype=float)
    travel = h[0] - h
    total = float(np.median(travel[-max(1, h.size // 50):]))
    if h.size < 20 or total <= 0:
        return False, ""
    rise = _end_change(f, 0.02)
    if rise <= 0:
        return False, ""
    first = travel <= 0.2 * total
    if first.sum() < 5 or np.ptp(travel[first]) <= 0:
        return False, ""
    slope = float(np.polyfit(travel[first], f[first], 1)[0])
    noise = float(np.std(np.diff(f)) / np.sqrt(2.0))
    ratio = slope / (rise / total)
    if ratio > 0.3 and slope * 0.2 * total > 5.0 * noise:
        return True, (f"in contact at the first approach point: the force rises from the start "
                      f"({ratio:.0%} of the mean rate over the first fifth of the travel); no baseline before contact")
    return False, ""


def build_curve(raw, *, source, path="") -> Curve:
    """A ``Curve`` from a reader's raw curve (see ``fitting.instruments``): segments classified,
    contact at the start checked."""
    segments = tuple(classify_segments(raw["segments"]))
    if not segments:
        raise DataError(f"{source}: curve {raw.get('index', 0)} holds no data points")
    warnings = []
    approach = next((s for s in segments if s.kind == "approach"), None)
    in_contact = False
    if approach is None:
        warnings.append(f"no approach segment (segments: {', '.join(s.kind for s in segments)})")
    else:
        in_contact, why = contact_at_start(approach.height_um, approach.force_pN)
        if in_contact:
            warnings.append(why)
    return Curve(segments, float(raw["spring_constant_N_per_m"]), source, os.fspath(path), int(raw.get("index", 0)),
                 raw.get("position_um"), raw.get("grid_index"), raw.get("probe"), in_contact, tuple(warnings),
                 {**raw.get("meta", {}), "spring_constant_source": raw.get("spring_constant_source", "file")})


def load_curves(path, **options) -> list:
    """Every curve of the instrument file at ``path`` as a list of ``Curve`` (maps and QI
    series: every curve, with its index and map position where recorded).

    Options, for what a file does not record (a value given overrides the file's):
    ``spring_constant`` (N/m), ``sensitivity_nm_per_V``, ``speed_um_per_s`` (ramp speed, for
    files without a time column, e.g. NanoScope text exports). Raises ``DataError`` (file name
    and reason, one line) for a file that gives no curve."""
    from . import instruments

    path = os.fspath(path)
    source = os.path.basename(path)
    curves = [build_curve(raw, source=source, path=path) for raw in instruments.read(path, **options)]
    for c in curves:
        if not (np.isfinite(c.spring_constant_N_per_m) and c.spring_constant_N_per_m > 0):
            raise DataError(f"{source}: spring constant {c.spring_constant_N_per_m} N/m is not > 0")
    return curves


# ----------------------------------------------------------------------------- inspection


def _rounded(x, digits=4):
    return None if x is None else float(f"{float(x):.{digits}g}")


def describe_curve(curve: Curve) -> dict:
    """A JSON-ready description of ``curve``: file, index, position, segments (kind, duration,
    points, speed for ramps, set point / mean force for holds), spring constant, probe, flags."""
    base = curve.baseline_pN
    segs = []
    for s in curve.segments:
        d = {"kind": s.kind, "duration_s": _rounded(s.duration_s), "points": s.points, "classified_by": s.classified_by}
        if s.kind in ("approach", "retract"):
            d["speed_um_per_s"] = _rounded(s.speed_um_per_s if s.speed_um_per_s is not None else s.measured_speed_um_per_s)
            d["speed_recorded"] = s.speed_um_per_s is not None
        if s.kind in ("approach", "hold_force") and s.setpoint_pN is not None:
            d["setpoint_pN"] = _rounded(s.setpoint_pN)
        if s.kind in ("hold_force", "hold_height", "pause"):
            d["mean_force_pN"] = _rounded(float(np.mean(s.force_pN)) - base)
            d["height_change_um"] = _rounded(_end_change(s.height_um))
        segs.append(d)
    return {
        "file": curve.source, "index": curve.index,
        "position_um": None if curve.position_um is None else [_rounded(v, 6) for v in curve.position_um],
        "grid_index": None if curve.grid_index is None else list(curve.grid_index),
        "segments": segs, "spring_constant_N_per_m": _rounded(curve.spring_constant_N_per_m, 6),
        "spring_constant_pN_per_um": _rounded(curve.spring_constant_pN_per_um, 6),
        "spring_constant_source": curve.meta.get("spring_constant_source", "file"),
        "probe": curve.probe, "in_contact_at_start": bool(curve.in_contact_at_start), "warnings": list(curve.warnings),
        "format": curve.meta.get("format"), "error": None,
    }


def inspect_files(paths, **options) -> list:
    """One JSON-ready record per curve of each file in ``paths`` (see ``describe_curve``); for a
    file that does not load, one record ``{"file", "index": None, "error": reason}``. ``options``
    as for ``load_curves``."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    records = []
    for path in paths:
        try:
            curves = load_curves(path, **options)
        except DataError as exc:
            records.append({"file": os.path.basename(os.fspath(path)), "index": None, "segments": [], "error": str(exc)})
            continue
        records += [describe_curve(c) for c in curves]
    return records


def _segment_text(d):
    extra = ""
    if "speed_um_per_s" in d:
        extra = f" {d['speed_um_per_s']:.3g} um/s"
    elif "setpoint_pN" in d:
        extra = f" set point {d['setpoint_pN']:.4g} pN"
    elif d["kind"].startswith("hold"):
        extra = f" {d['mean_force_pN']:.4g} pN"
    return f"{d['kind']} {d['duration_s']:.3g} s/{d['points']} pts{extra}"


def format_inspection(records) -> str:
    """``inspect_files``' records as a readable table, one line per curve."""
    lines = [f"{'file':<44} {'#':>5} {'position um':>17} {'k N/m':>8}  probe       contact  segments"]
    for r in records:
        name = r["file"] if len(r["file"]) <= 44 else "..." + r["file"][-41:]
        if r.get("error"):
            lines.append(f"{name:<44} {'-':>5} {'':>17} {'':>8}  error: {r['error']}")
            continue
        pos = "" if r["position_um"] is None else "{:.1f},{:.1f}".format(*r["position_um"])
        probe = "-" if not r["probe"] else f"{r['probe'].get('probe', '?')} {r['probe'].get('probe_radius_um', '')}um".strip()
        contact = "AT START" if r["in_contact_at_start"] else "ok"
        segs = "; ".join(_segment_text(d) for d in r["segments"])
        lines.append(f"{name:<44} {r['index']:>5} {pos:>17} {r['spring_constant_N_per_m']:>8.4g}  {probe:<11} {contact:<8} {segs}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- preprocessing

CONTACT_METHODS = ("threshold", "fit")


@dataclasses.dataclass(frozen=True)
class Preprocessed:
    """A raw approach curve after baseline and contact-point handling. The contact point, for a
    plot of the raw data: ``contact_index`` (first approach sample in contact),
    ``contact_height_um`` (piezo height at contact) and ``contact_time_s`` (raw time)."""

    curve: ForceCurve  # from the contact point on; depth >= 0
    baseline_slope_pN_per_um: float
    baseline_offset_pN: float
    noise_pN: float  # standard deviation of the baseline residual
    contact_height_um: float
    approach_points: int = 0  # the curve's first points that belong to the approach
    noise_dof: int = 0  # degrees of freedom of ``noise_pN``: the baseline's points less its line's two
    contact_index: int = 0
    contact_time_s: float = 0.0
    contact_method: str = "threshold"
    in_contact_at_start: bool = False
    exponent: float | None = None  # the fit method's power law exponent
    warnings: tuple = ()


def _fit_contact(x, f, *, exponent=1.5, tilt=True):
    """Least squares of F = c0 + c1 x + A max(x - xc, 0)^p over the approach (x: height
    travelled, um): the linear coefficients solved for each (xc, p), xc by a grid over the
    travel then a bounded scalar search, p fixed or free in [1, 3]. Returns (xc, c0, c1, A, p, sse)."""
    from scipy.optimize import minimize, minimize_scalar

    x = np.asarray(x, dtype=float)
    f = np.asarray(f, dtype=float)

    def solve(xc, p):
        cols = [np.ones_like(x)] + ([x] if tilt else []) + [np.clip(x - xc, 0.0, None) ** p]
        A = np.stack(cols, axis=1)
        coef, *_ = np.linalg.lstsq(A, f, rcond=None)
        r = f - A @ coef
        c0, c1 = coef[0], (coef[1] if tilt else 0.0)
        return float(r @ r), float(c0), float(c1), float(coef[-1])

    lo, hi = float(x.min()), float(np.percentile(x, 97))
    grid = np.linspace(lo, hi, 121)
    p0 = 1.5 if exponent is None else float(exponent)
    sse = [solve(xc, p0)[0] for xc in grid]
    j = int(np.argmin(sse))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    if exponent is None:
        res = minimize(lambda v: solve(v[0], v[1])[0], [grid[j], p0], method="Nelder-Mead",
                       bounds=[(lo, hi), (1.0, 3.0)], options={"xatol": 1e-6 * (hi - lo + 1e-12), "fatol": 1e-12})
        xc, p = float(res.x[0]), float(res.x[1])
    else:
        xc = float(minimize_scalar(lambda v: solve(v, p0)[0], bounds=(a, b), method="bounded",
                                   options={"xatol": 1e-7 * (hi - lo + 1e-12)}).x) if b > a else float(grid[j])
        p = p0
    s, c0, c1, amp = solve(xc, p)
    return xc, c0, c1, amp, p, s


def preprocess(
    height_um, force_pN, time_s, *, baseline_fraction=0.5, threshold=5.0, spring_constant=None, retract=None, meta=None,
    contact_method="threshold", tilt=True, exponent=1.5, in_contact_at_start=None, keep_after_release=False,
) -> Preprocessed:
    """Approach segment (height decreasing) -> force-depth curve from first contact.

    ``contact_method``:
    - ``"threshold"``: the baseline (offset, and tilt when ``tilt``) is a line fitted to force
      against height over the first ``baseline_fraction`` of the approach and subtracted; the
      contact point is the last point before the corrected force rises for good above
      ``threshold`` baseline noise levels;
    - ``"fit"``: F = c0 + c1 x + A max(x - xc, 0)^p fitted to the whole approach (x: height
      travelled; ``exponent`` p fixed, 1.5 for a Hertz sphere, or None to fit it in [1, 3]);
      the contact is the break point xc and the baseline the line c0 + c1 x (c1 = 0 without
      ``tilt``); verified against closed-form Hertz curves with a tilted, noisy baseline.
    A curve already in contact at its first point (``in_contact_at_start``; None: detected by
    ``contact_at_start``) has no baseline: its contact point is the first point, forces are
    taken as recorded (no offset or tilt removed) and a warning says so.
    With the cantilever's ``spring_constant`` (N/m) the depth is the indentation: the height
    travelled since contact less the cantilever's deflection F / k. ``retract``: the segments
    after the approach, as (height, force, time), appended with the same baseline and contact
    point up to the first point where the probe is back above the contact height (all of them
    with ``keep_after_release``). The curve's ``meta["deflection_reference_pN"]``: the force at
    which the deflection correction is zero (the contact's, or 0 for the fit method), so that
    the piezo travel since contact is ``depth + (force - deflection_reference_pN) / k``.
    """
    if contact_method not in CONTACT_METHODS:
        raise ParameterError(f"preprocess: contact_method = {contact_method!r}; expected one of {', '.join(CONTACT_METHODS)}")
    if not 0.0 < float(baseline_fraction) < 1.0:
        raise ParameterError(f"preprocess: baseline_fraction = {baseline_fraction}; expected a fraction in (0, 1)")
    if exponent is not None and not 0.5 <= float(exponent) <= 5.0:
        raise ParameterError(f"preprocess: exponent = {exponent}; expected None (fitted) or a power in [0.5, 5]")
    h, f, t = (np.asarray(a, dtype=float) for a in (height_um, force_pN, time_s))
    source = (meta or {}).get("source", "preprocess")
    if h.size < 10:
        raise ParameterError(f"{source}: the approach has {h.size} points; preprocessing needs at least 10")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(f))):
        raise ParameterError(f"{source}: the approach has non-finite heights or forces")
    if np.ptp(h) <= 0:
        raise ParameterError(f"{source}: the height does not change over the approach (a constant height channel)")
    n_approach = h.size
    warnings = []
    if in_contact_at_start is None:
        in_contact_at_start, why = contact_at_start(h, f)
        if in_contact_at_start:
            warnings.append(why)
    p_used = None
    if in_contact_at_start:
        k, slope, offset, h_c = 0, 0.0, 0.0, float(h[0])
        noise = float(np.std(np.diff(f)) / np.sqrt(2.0))
        dof = max(n_approach - 2, 1)
        warnings.append("contact point at the first point; forces as recorded (no baseline removed)")
    elif contact_method == "threshold":
        n_base = max(3, int(baseline_fraction * h.size))
        if tilt:
            slope, offset = np.polyfit(h[:n_base], f[:n_base], 1)
        else:
            slope, offset = 0.0, float(np.mean(f[:n_base]))
        corrected = f - (slope * h + offset)
        noise = float(np.std(corrected[:n_base]))
        above = corrected > threshold * max(noise, 1e-12)
        below = np.flatnonzero(~above)
        if above.sum() == 0 or below.size == 0 or below[-1] >= h.size - 3:
            raise ParameterError(f"{source}: no contact found (the corrected force never rises above the baseline noise)")
        k = int(below[-1])
        h_c, dof = float(h[k]), n_base - 2
    else:
        x = h[0] - h
        xc, c0, c1, amp, p_used, _ = _fit_contact(x, f, exponent=exponent, tilt=tilt)
        pre = x < xc
        if amp <= 0 or pre.sum() < 5 or (~pre).sum() < 3:
            raise ParameterError(f"{source}: no contact found by the fit (break point at {xc:.3g} um of {x.max():.3g} um travelled)")
        slope, offset = -c1, c0 + c1 * h[0]  # c0 + c1 x = offset + slope h with x = h[0] - h
        k = int(np.flatnonzero(~pre)[0])
        h_c = float(h[0] - xc)
        resid = f[pre] - (c0 + c1 * x[pre])
        noise, dof = float(np.sqrt(resid @ resid / max(pre.sum() - 2, 1))), int(pre.sum()) - 2
    corrected = f - (slope * h + offset)
    if retract is not None:
        hr, fr, tr = (np.asarray(a, dtype=float) for a in retract)
        back = np.flatnonzero(hr >= h_c)
        end = int(back[0]) + 1 if back.size and not keep_after_release else hr.size
        h, t = np.concatenate([h, hr[:end]]), np.concatenate([t, tr[:end]])
        corrected = np.concatenate([corrected, fr[:end] - (slope * hr[:end] + offset)])
    depth = h_c - h[k:]
    base_force = 0.0 if contact_method == "fit" and not in_contact_at_start else corrected[k]
    if spring_constant is not None:
        if not float(spring_constant) > 0:
            raise ParameterError(f"preprocess: spring_constant = {spring_constant} N/m must be > 0")
        depth = depth - (corrected[k:] - base_force) / float(spring_constant) * 1e-6  # pN / (N/m) = 1e-6 um
    keep = np.concatenate([[True], np.diff(t[k:]) > 0])
    meta = dict(meta or {})
    if spring_constant is not None:
        meta["deflection_reference_pN"] = float(base_force)
    curve = ForceCurve(t[k:][keep] - t[k], depth[keep], corrected[k:][keep], meta)
    return Preprocessed(curve, float(slope), float(offset), noise, h_c, n_approach - k, int(dof), k, float(t[k]),
                        contact_method, bool(in_contact_at_start), p_used, tuple(warnings))


SEGMENT_CHOICES = ("approach", "cycle", "hold", "all")
HOLD_KINDS = ("hold_height", "hold_force")


def _segment_span(curve: Curve, segment: str) -> list:
    """The segments of ``curve`` that ``segment`` (one of ``SEGMENT_CHOICES``) fits, from its
    first approach on; DataError naming the file, the curve and its segments where they are
    missing."""
    kinds = curve.kinds
    what = f"{curve.source}: curve {curve.index}"
    if "approach" not in kinds:
        raise DataError(f"{what} has no approach segment (its segments: {', '.join(kinds)})")
    i = kinds.index("approach")
    after = list(curve.segments[i + 1:])
    if segment == "approach":
        return [curve.segments[i]]
    if segment == "cycle":
        last = next((j for j, s in enumerate(after) if s.kind == "retract"), None)
        if last is None:
            raise DataError(f"{what} has no retract segment after its approach (its segments: {', '.join(kinds)}); "
                            "--segment cycle needs one")
        return [curve.segments[i]] + after[: last + 1]
    if segment == "hold":
        n = next((j for j, s in enumerate(after) if s.kind not in HOLD_KINDS), len(after))
        if n == 0:
            raise DataError(f"{what} has no hold after its approach (its segments: {', '.join(kinds)}); --segment hold "
                            "needs a hold_height or hold_force segment right after the approach")
        return [curve.segments[i]] + after[:n]
    return [curve.segments[i]] + after


def preprocess_curve(curve: Curve, *, segment="approach", **kwargs) -> Preprocessed:
    """``preprocess`` applied to a loaded ``Curve`` with the curve's spring constant; the
    points fitted depend on ``segment``:

    - ``"approach"``: the first approach segment, from contact;
    - ``"cycle"``: that approach and every segment after it up to the first retract, holds
      included, until the probe is back above the contact height;
    - ``"hold"``: the approach and the hold(s) (``hold_height``, ``hold_force``) right after
      it. The approach points are fitted too, not only the hold's: the simulation runs the
      approach anyway (it sets the cell's state at the start of the hold), and its points
      carry the instantaneous modulus that the hold's creep or relaxation is measured against;
    - ``"all"``: every segment in file order from the approach's contact on (holds, the
      retract, pauses after it, further ramps), the points after the probe has left the cell
      kept (the model's probe is then out of contact). Pauses before the approach are out of
      contact, the cell at rest: they are not simulated.

    The result's ``curve.meta`` records ``segment``, the kinds fitted (``segment_kinds``, space
    separated), the time from the curve's first point at which each starts
    (``segment_starts_s``), ``force_controlled`` (a ``hold_force`` segment among them: the fit
    then drives the model by the piezo height with the cantilever as a spring in series,
    ``fitting.model.IndentationModel``'s ``drive``), the spring constant and the force at which
    the deflection correction is zero (``deflection_reference_pN``), so that the piezo travel
    since contact is ``depth + (force - deflection_reference_pN) / k``. ``kwargs``: the options of
    ``preprocess`` (contact_method, baseline_fraction, threshold, tilt, exponent)."""
    if segment not in SEGMENT_CHOICES:
        raise ParameterError(f"segment = {segment!r}; expected one of {', '.join(SEGMENT_CHOICES)}")
    span = _segment_span(curve, segment)
    a = span[0]
    retract = None
    if len(span) > 1:
        retract = tuple(np.concatenate([getattr(s, name) for s in span[1:]]) for name in ("height_um", "force_pN", "time_s"))
    meta = {"source": curve.source, "segment": segment, "spring_constant_N_per_m": curve.spring_constant_N_per_m,
            "curve_index": curve.index}
    speed = a.speed_um_per_s if a.speed_um_per_s is not None else a.measured_speed_um_per_s
    meta["speed_um_per_s"] = float(speed)
    if curve.position_um is not None:
        meta["position_x_um"], meta["position_y_um"] = curve.position_um
    if curve.probe:
        meta.update(curve.probe)
    res = preprocess(a.height_um, a.force_pN, a.time_s, spring_constant=curve.spring_constant_N_per_m, retract=retract,
                     meta=meta, in_contact_at_start=True if curve.in_contact_at_start else None,
                     keep_after_release=segment == "all", **kwargs)
    t0 = res.contact_time_s
    kinds, starts = [], []
    for s in span:
        if s.time_s[-1] < t0 or float(s.time_s[0]) - t0 > float(res.curve.time_s[-1]):
            continue  # before contact, or after the probe left the cell
        kinds.append(s.kind)
        starts.append(max(float(s.time_s[0]) - t0, 0.0))
    res.curve.meta.update({"segment_kinds": " ".join(kinds), "segment_starts_s": " ".join(f"{v:.10g}" for v in starts),
                           "force_controlled": "hold_force" in kinds})
    if curve.in_contact_at_start and not any("in contact" in w for w in res.warnings):
        res = dataclasses.replace(res, warnings=tuple(curve.warnings) + res.warnings)
    return res


def load_afm(path, *, index=0, segment="approach", baseline_fraction=0.5, threshold=5.0, contact_method="threshold",
             tilt=True, exponent=1.5, **options) -> Preprocessed:
    """An instrument file (JPK binary or text, NanoScope text, Chiaro, or any format afmformats
    reads): its ``index``-th curve (0 = first, in file order), the segments ``segment`` names
    (one of ``SEGMENT_CHOICES``, see ``preprocess_curve``: ``"approach"``, ``"cycle"``,
    ``"hold"``, ``"all"``), in um and pN and preprocessed (see ``preprocess``; the depth is corrected for the cantilever deflection
    with the file's spring constant). ``options``: as for ``load_curves`` (spring_constant,
    sensitivity_nm_per_V, speed_um_per_s)."""
    if segment not in SEGMENT_CHOICES:
        raise ParameterError(f"load_afm: segment = {segment!r}; expected one of {', '.join(SEGMENT_CHOICES)}")
    curves = load_curves(path, **options)
    if not 0 <= index < len(curves):
        raise ParameterError(f"load_afm: index = {index} but {os.fspath(path)!r} holds {len(curves)} curve(s)")
    return preprocess_curve(curves[index], segment=segment, baseline_fraction=baseline_fraction, threshold=threshold,
                            contact_method=contact_method, tilt=tilt, exponent=exponent)
