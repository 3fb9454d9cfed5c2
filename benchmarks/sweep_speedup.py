"""The sweep's parallel speed-up: ``python benchmarks/sweep_speedup.py --out DIR``.

Runs a fixed study (default: the shipped ``speedup`` spec, 10 runs of 4 simulated s) with each
worker count in turn (default 1 and 2, three rounds), each from a clean folder, cluster start-up
included, and writes ``DIR/speedup.json`` (see :func:`slopebal_drake.sweep.measure_speedup`).
Run it on a quiet machine.
"""

import argparse
import sys

from slopebal_drake import sweep


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--spec", default="speedup", help="study spec name or path (speedup)")
    parser.add_argument("--workers", default="1,2", help="worker counts, comma separated (1,2)")
    parser.add_argument("--repeats", default="3",
                        help="rounds of the worker counts, timed in turn; medians (3)")
    args = parser.parse_args(argv)
    try:
        counts = tuple(int(w) for w in args.workers.split(","))
    except ValueError:
        parser.error(f"argument --workers: comma-separated integers >= 1 (got {args.workers!r})")
    try:
        repeats = int(args.repeats)
    except ValueError:
        parser.error(f"argument --repeats: an integer >= 1 (got {args.repeats!r})")
    try:
        result = sweep.measure_speedup(sweep.load_study(args.spec), args.out, workers=counts,
                                       repeats=repeats, progress=True)
    except sweep.StudyError as e:
        parser.error(str(e))
    for n in counts:
        k = str(n)
        rounds = ", ".join(f"{x:.2f}" for x in result["speedup_repeats"][k])
        one = result["run_wall_s_mean"][k]
        one = "-" if one is None else f"{one:.1f} s"
        print(f"{n} worker(s): {result['wall_s'][k]:.1f} s, speed-up "
              f"{result['speedup'][k]:.2f}x (rounds: {rounds}), one run {one}, "
              f"failed runs {result['failed'][k]}")
    print(f"load average {result['loadavg_start']} -> {result['loadavg_end']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
