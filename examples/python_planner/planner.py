"""A planner in Python, from outside the project: trot at a constant speed and turn rate.

Its config is its own (TOML, `cruise.toml`); the contract comes from the `quadvmc` package
(`pip install ./python`). Run by the supervisor as `python_planner` (the wrapper beside it)."""

import sys
import tomllib

from quadvmc import bus, cli, task
from quadvmc import contract as c

FIELDS = ("forward_mps", "yaw_rate_rad_s", "rate_hz", "height_m", "step_height_m", "stance_s", "swing_s")


def load(path):
    """The config at `path`, checked: an error names the file, the line and column or the field."""
    try:
        with open(path, "rb") as f:
            cfg = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{path}: {e}") from None
    for k in cfg.keys() - set(FIELDS):
        raise ValueError(f"{path}: field `{k}`: unknown (expected one of {', '.join(FIELDS)})")
    for k in FIELDS:
        if not isinstance(cfg.get(k), (int, float)):
            raise ValueError(f"{path}: field `{k}`: missing, or not a number")
    if not 0.0 <= cfg["forward_mps"] <= 1.0:
        raise ValueError(f"{path}: field `forward_mps`: must be in [0, 1] m/s")
    for k in ("rate_hz", "height_m", "stance_s", "swing_s"):
        if cfg[k] <= 0:
            raise ValueError(f"{path}: field `{k}`: must be > 0")
    return cfg


def facts(path, _args):
    cfg = load(path)
    return {"planner": {"period_s": 1.0 / cfg["rate_hz"], "gait_cycle_s": cfg["stance_s"] + cfg["swing_s"]}}


class Cruise(task.Task):
    def __init__(self, cfg, tick_s):
        self.cfg = cfg
        self.period = max(1, round(1.0 / (cfg["rate_hz"] * tick_s)))

    def period_ticks(self):
        return self.period

    def step(self, estimate, tick, next_tick):
        cfg = self.cfg
        return c.PlanSample(
            header=bus.from_estimate(estimate),
            gait=c.Gait.TROT,
            forward_mps=cfg["forward_mps"],
            yaw_rate_rad_s=cfg["yaw_rate_rad_s"],
            height_m=cfg["height_m"],
            step_height_m=cfg["step_height_m"],
            stance_s=cfg["stance_s"],
            swing_s=cfg["swing_s"],
            valid_for_s=2.0 / cfg["rate_hz"],
            planned_speed_mps=cfg["forward_mps"],
        )


def run(args):
    cfg = load(args.config)
    task.run(Cruise(cfg, cli.scenario_dt_s(args.scenario)), args)


if __name__ == "__main__":
    sys.exit(cli.main("A cruise planner in Python.", facts, run))
