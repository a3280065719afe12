"""The shipped scenarios' reference choices (``winding: robust``), made afresh and recorded.

For every shipped scenario whose winding is ``robust`` (the default), the choice of
:func:`dip_swingup.catalog.winding_choice` is made without recorded choices, printed with its
figures, and written to ``dip_swingup/reference_choices.json`` (``--write``), under the key of
the scenario's content. The commands then read it instead of screening again; a scenario
edited since has another key, and ``tests/test_winding_choice.py`` says which record is
missing.

    .venv/bin/python benchmarks/reference_choices.py            # print only
    .venv/bin/python benchmarks/reference_choices.py --write    # and record
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from dip_env.bench import load_scenario
from dip_env.bench.scenario import scenario_names
from dip_swingup.catalog import winding_choice
from dip_swingup.winding_choice import (CHOICE_RULE, SCREENING_LOOK, SCREENING_SEED,
                                        SCREENING_TRIALS, SHIPPED_CHOICES, choice_key)

RECORD = Path(__file__).resolve().parents[1] / "dip_swingup" / SHIPPED_CHOICES
COMMAND = "python benchmarks/reference_choices.py --write"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help=f"write {RECORD.name}")
    args = parser.parse_args(argv)
    choices = {}
    for name in scenario_names():
        scenario = load_scenario(name)
        if scenario["winding"] != "robust":
            print(f"{name}: winding {scenario['winding']} (not chosen)")
            continue
        start = time.perf_counter()
        choice = winding_choice(scenario, recorded=False)
        seconds = time.perf_counter() - start
        print(f"{name} ({seconds:.1f} s): {choice.summary()}", flush=True)
        choices[choice_key(scenario)] = {"scenario": name, "seconds": round(seconds, 1),
                                         "choice": choice.to_dict()}
    if args.write:
        RECORD.write_text(json.dumps(
            {"made_by": COMMAND, "rule": CHOICE_RULE,
             "screening": {"trials": SCREENING_TRIALS, "look": SCREENING_LOOK,
                           "seed": SCREENING_SEED},
             "choices": choices}, indent=1) + "\n")
        print(f"wrote {RECORD}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
