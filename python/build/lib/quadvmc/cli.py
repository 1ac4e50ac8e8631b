"""The command line every process of the stack takes (docs/contract.md, section 2)."""

import argparse
import json
import sys
import traceback


def parser(description):
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--domain", required=True, help="the run's domain")
    p.add_argument("--robot", required=True, help="robot description (RON)")
    p.add_argument("--scenario", required=True, help="scenario (RON)")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--instance", type=int, default=0)
    p.add_argument("--config", help="this process's own config")
    p.add_argument("--rt-priority", type=int)
    p.add_argument("--cpu", type=int)
    p.add_argument("--lock-memory", action="store_true")
    return p


def main(description, check, run, argv=None):
    """`PROGRAM --check-config FILE [ARGS]` prints `check(FILE, ARGS)` (a dict of facts) as JSON
    and exits 0, or prints the error and exits 2; any other command line is parsed and handed
    to `run(args)`. An error in `run` is printed and exits 2."""
    argv = sys.argv[1:] if argv is None else argv
    if "--check-config" in argv:
        at = argv.index("--check-config")
        if at + 1 >= len(argv):
            print("--check-config needs a file", file=sys.stderr)
            return 2
        rest = argv[:at] + argv[at + 2 :]
        try:
            print(json.dumps(check(argv[at + 1], rest)))
            return 0
        except Exception as e:  # the reason, for the supervisor to show
            print(e, file=sys.stderr)
            return 2
    args = parser(description).parse_args(argv)
    try:
        run(args)
        return 0
    except Exception:
        traceback.print_exc()
        return 2


def scenario_dt_s(path):
    """The scenario's tick period `sim.dt_s`, s, read from its RON text."""
    import re

    with open(path, encoding="utf-8") as f:
        m = re.search(r"\bdt_s\s*:\s*([0-9.eE+-]+)", f.read())
    if m is None:
        raise ValueError(f"{path}: no `sim.dt_s`")
    return float(m.group(1))
