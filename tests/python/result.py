"""The line a tests/python script ends with, `RESULT {json}`, which the Rust tests parse (`script_result`)."""

import json
import sys


def run_and_report(run, out):
    """Runs `run()`, then prints `RESULT` with `out` and exits 0: an exception that stopped the run is reported as
    `out["error"]` (its type and text), for the Rust test to show with everything else, else `error` is None."""
    out["error"] = None
    try:
        run()
    except Exception as error:
        out["error"] = f"{type(error).__name__}: {error}"
    print("RESULT " + json.dumps(out), flush=True)
    sys.exit(0)
