"""Run the performance benchmark from a checkout: ``python benchmarks/run_bench.py --out DIR``.

Same options as ``slopebal bench`` (``--seconds S``, ``--repeats N``,
``--contact point|hydroelastic|both``, ``--quiet``); writes ``DIR/bench.json`` and prints the
table.  See ``benchmarks/README.md``.
"""

import sys

from slopebal_drake.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], command="bench", prog="python benchmarks/run_bench.py"))
