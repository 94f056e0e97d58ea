"""The whole benchmark suite in one command: every script in turn (each rewrites its own
section of RESULTS.md), then a summary section at the top with each script's wall time and
exit status and one table of every goal found in the sections, with whether it is met.

    python benchmarks/run_all.py             # the full suite (about an hour on 2 cores)
    python benchmarks/run_all.py --quick     # every script's smoke run; prints, writes nothing
    python benchmarks/run_all.py --only bench_fit bench_peer
    python benchmarks/run_all.py --summary   # only rebuild the summary from RESULTS.md

A goal is read from the sections' tables: a column whose header starts with "goal" holds
"met" or "not met" for its row (or a "goal" column gives the goal and a "met" column the
verdict). The scripts record the JAX backend and the device (the card's name on a GPU) in their
machine lines; on a GPU run the suite with ``--results FILE`` (passed to every script as
``JAXCELL_RESULTS``) to report the card's numbers apart from the CPU's.
"""

import argparse
import os
import re
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _common  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPTS = ("profile_cycle", "profile_compile", "bench_tangent", "bench_newton", "bench_fit", "bench_compliance", "bench_transit", "bench_sweep", "bench_scaling", "bench_peer", "bench_diagnose", "bench_propose")
SUMMARY = "summary"


def sections(text: str) -> dict:
    """Section name -> its markdown body, for every marked section of a results file."""
    return {m.group(1): m.group(2) for m in re.finditer(r"<!-- (\S+):start -->\n(.*?)<!-- \1:end -->", text, re.S)}


def _tables(body: str):
    """(title, header, rows) of every markdown table in ``body``; title: the nearest heading above."""
    title, lines = "", body.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            title = line.lstrip("#").strip()
        if line.startswith("|") and i + 1 < len(lines) and re.match(r"^\|\s*:?-", lines[i + 1]):
            header = [c.strip() for c in line.strip().strip("|").split("|")]
            rows, i = [], i + 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            yield title, header, rows
            continue
        i += 1


def goals(text: str) -> list:
    """[section, where, goal, measured row, verdict] for every goal in the results file."""
    out = []
    for name, body in sections(text).items():
        if name == SUMMARY:
            continue
        for title, header, rows in _tables(body):
            for col, head in enumerate(header):
                if not head.lower().startswith("goal"):
                    continue
                for row in rows:
                    if col >= len(row):
                        continue
                    if head.lower() == "goal" and col + 1 < len(row):
                        goal, verdict = row[col], row[col + 1]
                    else:
                        goal, verdict = head, row[col]
                    if verdict.strip("* ") not in ("met", "not met"):
                        continue
                    # the row's label and the measured figures: ratios, wall times, exponents (else the
                    # column just before the goal)
                    keys = [k for k, h in enumerate(header) if k != col and re.search(r"^ratio($| peer)|wall|\(s\)|exponent", h)]
                    shown = sorted({0, *(keys or [max(col - 1, 0)])})
                    measured = "; ".join(f"{header[k]} {row[k]}" for k in shown)
                    out.append([name, title, goal, measured, verdict.strip("* ")])
    return out


def summary(text: str, runs: list) -> str:
    found = goals(text)
    met = sum(1 for g in found if g[-1] == "met")
    body = ["## Summary (`benchmarks/run_all.py`)", "", _common.machine_markdown(_common.machine_info()), ""]
    if runs:
        body += [_common.markdown_table(["script", "exit status", "wall (s)"], runs), ""]
    body += [f"Goals: {met} of {len(found)} met.", "",
             _common.markdown_table(["section", "table", "goal", "measured", "verdict"], found, align="lllll"), ""]
    return "\n".join(body)


def place_summary(text: str, body: str) -> str:
    """``text`` with its summary section replaced by ``body``, placed before the first other
    marked section (at the end when there is none)."""
    text = re.sub(rf"<!-- {SUMMARY}:start -->.*?<!-- {SUMMARY}:end -->\n*", "", text, flags=re.S)
    block = f"<!-- {SUMMARY}:start -->\n{body.rstrip()}\n<!-- {SUMMARY}:end -->\n\n"
    first = re.search(r"<!-- \S+:start -->", text)
    if first is None:
        return text.rstrip("\n") + "\n\n" + block
    return text[: first.start()] + block + text[first.start():]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="each script's --quick run; prints only")
    parser.add_argument("--only", nargs="+", choices=SCRIPTS, help="run these scripts only")
    parser.add_argument("--summary", action="store_true", help="only rebuild the summary section from RESULTS.md")
    parser.add_argument("--results", help="write this results file instead of benchmarks/RESULTS.md (e.g. a GPU run's)")
    args = parser.parse_args(argv)
    if args.results:
        os.environ["JAXCELL_RESULTS"] = os.path.abspath(args.results)  # read by _common in every script
        _common.RESULTS_PATH = os.environ["JAXCELL_RESULTS"]
    runs, failed = [], 0
    if not args.summary:
        for name in args.only or SCRIPTS:
            start = time.perf_counter()
            cmd = [sys.executable, os.path.join(HERE, name + ".py")] + (["--quick"] if args.quick else [])
            print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
            rc = subprocess.run(cmd, check=False).returncode
            failed += rc != 0
            runs.append([name, rc, f"{time.perf_counter() - start:.0f}"])
    if args.quick:
        return 1 if failed else 0
    try:
        with open(_common.RESULTS_PATH, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        print(f"no results file {_common.RESULTS_PATH}: nothing to summarise", file=sys.stderr)
        return 1
    body = summary(text, runs)
    print(body)
    _common.write_atomic(_common.RESULTS_PATH, place_summary(text, body))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
