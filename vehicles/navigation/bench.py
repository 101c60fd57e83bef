"""The navigation's accuracy and CPU in the target setting (docs/navigation.md):

    python -m vehicles.navigation.bench [--seeds 20] [--duration 600] [--ticks 5000] [--no-accuracy]

Accuracy: a follower 10, 21 and 30 m from its leader on the S-shaped kinematic track (vehicles.navigation.track),
``seeds`` runs each. Cases: the relative fix with a leader believed where it is; dead reckoning alone (DVL and
AHRS); the relative fix with a leader believed 5 m off; with a leader believed where its own dead reckoning puts it
(a 1 degree heading bias, 0.3 % scale error); with the frame-drift states and a leader believed where it is; with a
leader believed sliding steadily at 0.023 m/s, without and with the frame-drift states. Measured: the
relative-position error (the follower's estimate relative to the leader's believed position, less the true relative
position) after the first minute: RMS over the seeds and the time, per range and over all; its 95th percentile; the
position NEES (a leader believed where it is). CPU: process time of Navigator.update (sensors and filter) per tick,
and of its two halves. The fleet's machine-speed figure comes from ``python -c "from fleet.bench import
machine_speed; print(machine_speed())"`` (not imported here: vehicles/ imports nothing of fleet/).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

if __name__ == "__main__":  # a process of its own: set up before numpy and numba load
    from vehicles.process import prepare

    prepare()

import msgspec  # noqa: E402
import numpy as np  # noqa: E402
from msgspec.structs import replace  # noqa: E402

from vehicles.models import get_model  # noqa: E402
from vehicles.navigation.config import FilterConfig, NavigationConfig, RelativeFixConfig  # noqa: E402
from vehicles.navigation.navigator import Navigator  # noqa: E402
from vehicles.navigation.track import fly, formation_truth, leader_dead_reckoning  # noqa: E402

OFFSETS = ((-10.0, 0.0, 0.0), (-15.0, 15.0, 1.0), (-20.0, -22.0, -1.0))  # 10, 21 and 30 m from the leader
WARM_UP_S = 60.0
SLIDE = np.array([0.016, -0.016, 0.0])  # m/s: 0.023 m/s, a current the leader's navigation does not know
DRIFT_STATES = FilterConfig(leader_drift_sigma_m_s=0.03, leader_drift_walk_m_s_per_sqrt_s=1e-3)


def target_config(seed: int, relative: bool = True) -> NavigationConfig:
    """The target setting: the defaults of every sensor (DVL 0.02 m/s and 0.3 %, roll and pitch 0.1 deg, heading
    0.5 deg with a bias of 0.5 deg at the start walking 1 deg in 10 min (1-sigma), depth 0.05 m), no absolute
    fix, and a relative fix every 2 s (0.1 m + 0.5 % of range, 1 deg, 10 % lost) or none."""
    return NavigationConfig(relative_fix=RelativeFixConfig() if relative else None, seed=seed)


def believed_true(leader: np.ndarray) -> np.ndarray:
    return leader[:, 0:3].copy()


def believed_5m_off(leader: np.ndarray) -> np.ndarray:
    return leader[:, 0:3] + np.array([3.0, 4.0, 0.0])


def believed_sliding(leader: np.ndarray) -> np.ndarray:
    return leader[:, 0:3] + np.outer(np.arange(leader.shape[0]), SLIDE)


CASES: dict[str, tuple[bool, Callable[[np.ndarray], np.ndarray], FilterConfig | None]] = {
    "relative fix": (True, believed_true, None),
    "dead reckoning only": (False, believed_true, None),
    "relative fix, leader believed 5 m off": (True, believed_5m_off, None),
    "relative fix, leader believed by its own dead reckoning (1 deg, 0.3 %)": (True, leader_dead_reckoning, None),
    "relative fix, frame-drift states": (True, believed_true, DRIFT_STATES),
    "relative fix, leader believed sliding 0.023 m/s": (True, believed_sliding, None),
    "relative fix, leader believed sliding 0.023 m/s, frame-drift states": (True, believed_sliding, DRIFT_STATES),
}


def accuracy(seeds: int, duration: float, relative: bool,
             believed: Callable[[np.ndarray], np.ndarray] = believed_true,
             filter_config: FilterConfig | None = None) -> dict[str, float]:
    model = get_model("remus100")
    sq, per_range, nees, counts = [], {}, [], []
    for i, offset in enumerate(OFFSETS):
        leader, follower = formation_truth(duration, offset)
        lb = believed(leader)
        here = []
        for seed in range(seeds):
            cfg = target_config(1000 * i + seed, relative)
            if filter_config is not None:
                cfg = replace(cfg, filter=filter_config)
            flight = fly(cfg, model, leader, follower, leader_believed=lb)
            err = flight.relative_error()[int(WARM_UP_S):]
            here.append(np.sum(err**2, axis=1))
            if believed is believed_true:
                nees.append(flight.nees()[int(WARM_UP_S):])
            counts.append(flight.counts)
        per_range[f"rms_{np.linalg.norm(offset):.0f}m"] = math.sqrt(float(np.mean(here)))
        sq.extend(here)
    sq_all = np.concatenate(sq)
    out = {"rms_m": math.sqrt(float(sq_all.mean())), **per_range, "p95_m": float(np.percentile(np.sqrt(sq_all), 95))}
    if nees:
        out["mean_nees"] = float(np.mean(np.concatenate(nees)))
    out["relative_used"] = float(np.mean([c.relative_used for c in counts]))
    out["relative_rejected"] = float(np.mean([c.relative_rejected for c in counts]))
    out["reacquisitions"] = float(np.mean([c.reacquisitions for c in counts]))
    return out


def cpu(ticks: int) -> dict[str, float]:
    """Process time per tick (microseconds) of Navigator.update, of its sensors and of its filter, in the target
    setting, with the compiled code already loaded."""
    model = get_model("remus100")
    leader, follower = formation_truth(float(ticks))
    truth = np.zeros((follower.shape[0], model.n_state))
    truth[:, 0:12] = follower
    lt = leader[:, 0:3].copy()

    def run(what: str) -> float:
        nav = Navigator(target_config(7), model, truth[0])
        readings = [nav.sensors.measure(k * 1.0, truth[k], lt[k]) for k in range(ticks)] if what == "fuse" else None
        nav = Navigator(target_config(7), model, truth[0])
        start = time.process_time()
        if what == "update":
            for k in range(ticks):
                nav.update(k * 1.0, truth[k], lt[k], lt[k])
        elif what == "sensors":
            for k in range(ticks):
                nav.sensors.measure(k * 1.0, truth[k], lt[k])
        else:
            for k in range(ticks):
                nav.fuse(readings[k], lt[k], truth[k, 12:])
        return 1e6 * (time.process_time() - start) / ticks

    run("update")  # warm: numba's compiled code loaded, caches filled
    best = {what: min(run(what) for _ in range(3)) for what in ("update", "sensors", "fuse")}
    return {"update_us": best["update"], "sensors_us": best["sensors"], "filter_us": best["fuse"]}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per geometry (three geometries)")
    ap.add_argument("--duration", type=float, default=600.0, help="s of each run")
    ap.add_argument("--ticks", type=int, default=5000, help="ticks of the CPU measurement")
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args(argv)
    print(f"CPU per tick (us, best of 3 over {args.ticks} ticks): {cpu(args.ticks)}")
    if not args.no_accuracy:
        for name, (relative, believed, filter_config) in CASES.items():
            res = accuracy(args.seeds, args.duration, relative, believed, filter_config)
            print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in res.items()), flush=True)
    print("config:", msgspec.json.encode(target_config(0)).decode())


if __name__ == "__main__":
    main()
