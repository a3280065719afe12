"""Helpers shared by the commands: argument help, scenario options, JSON output, errors."""

from __future__ import annotations

import json
import math
import sys


REFERENCE_WINDING_HELP = ("the reference's upright end state: robust (the one whose closed loop "
                           "strays least under the scenario's imperfections, where a screening "
                           "confirms it, else the cheapest; made once per scenario and kept), "
                           "best (the cheapest), paper (every link at pi, as the paper's method "
                           "finds it) or a pinned winding such as 1,-1, written --winding=-1,1 "
                           "when it starts with a minus (default: the scenario's; robust unless "
                           "it says)")


IMPERFECTIONS_HELP = ("how the scenario meets another --pendulum: scaled (its frictions, "
                      "noises, pushes and the sweeps' disturbance levels carried to the "
                      "pendulum's weight, size and time scale, as "
                      "dip_env.bench.scaled_scenario does; the default) or as-written (its "
                      "numbers in N, m and rad/s as they stand)")


def add_imperfections_option(parser) -> None:
    """``--imperfections scaled|as-written``, for the commands that take a scenario and a
    pendulum."""
    parser.add_argument("--imperfections", choices=("scaled", "as-written"), default="scaled",
                        help=IMPERFECTIONS_HELP)


def on_pendulum(scenario: dict, pendulum, args) -> dict:
    """The scenario on ``pendulum`` (None keeps its own), its imperfections as
    ``--imperfections`` says."""
    from dip_env.bench import with_pendulum

    return with_pendulum(scenario, pendulum, scaled=args.imperfections == "scaled")


def with_options(scenario: dict, args) -> dict:
    """The scenario with the pendulum, its imperfections and the reference winding the
    command line asks for."""
    from dip_env.bench import validate_scenario

    scenario = on_pendulum(scenario, args.pendulum, args)
    if args.winding is None:
        return scenario
    text = args.winding.strip()
    try:
        winding = (text if text in ("paper", "best", "robust")
                   else [int(w) for w in text.split(",")])
    except ValueError as exc:
        raise ValueError(f"--winding must be 'paper', 'best', 'robust' or comma-separated odd "
                         f"integers, "
                         f"got {args.winding!r}") from exc
    return validate_scenario({**scenario, "winding": winding})


PENDULUM_HELP = ("the pendulum: a shipped name (dip, the default; tip) or a YAML/JSON "
                  "parameter file")


def strict_json(value):
    """``value`` with every non-finite float replaced by None: "not reached" is null, and
    the output is strict JSON that any parser reads."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def write_json(path, data):
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(strict_json(data), indent=2, allow_nan=False) + "\n")


def fail(command: str, error) -> int:
    """Say what went wrong in one line on stderr, and return the usage-error exit code."""
    print(f"dip-swingup {command}: {error}", file=sys.stderr)
    return 2
