"""The navigation's accuracy and CPU in the target setting (docs/navigation.md):

    python -m vehicles.navigation.bench [--seeds 20] [--duration 600] [--ticks 5000]

Accuracy: a follower 10, 21 and 30 m from its leader on the S-shaped kinematic track (vehicles.navigation.track),
its navigation with the relative fix and without (dead reckoning on DVL and AHRS only), and with the relative fix
and a leader believed 5 m from where it is; the relative-position error (the follower's estimate relative to the
leader's believed position, against the truth), RMS over the seeds and the run after its first minute, and its
final spread. CPU: process time of Navigator.update (sensors and filter) per tick, and of its two halves. The
fleet's machine-speed figure comes from ``python -c "from fleet.bench import machine_speed; print(machine_speed())"``
(not imported here: vehicles/ imports nothing of fleet/).
"""

from __future__ import annotations

import argparse
import math
import time

import msgspec
import numpy as np

from vehicles.models import get_model
from vehicles.navigation.config import NavigationConfig, RelativeFixConfig
from vehicles.navigation.navigator import Navigator
from vehicles.navigation.track import fly, formation_truth

OFFSETS = ((-10.0, 0.0, 0.0), (-15.0, 15.0, 1.0), (-20.0, -22.0, -1.0))  # 10, 21 and 30 m from the leader
WARM_UP_S = 60.0


def target_config(seed: int, relative: bool = True) -> NavigationConfig:
    """The target setting: the defaults of every sensor (DVL 0.02 m/s and 0.3 %, roll and pitch 0.1 deg, heading
    0.5 deg with a bias of 0.5 deg at the start walking 1 deg in 10 min (1-sigma), depth 0.05 m), no absolute
    fix, and a relative fix every 2 s (0.1 m + 0.5 % of range, 1 deg, 10 % lost) or none."""
    return NavigationConfig(relative_fix=RelativeFixConfig() if relative else None, seed=seed)


def accuracy(seeds: int, duration: float, relative: bool, leader_offset=(0.0, 0.0, 0.0)) -> dict[str, float]:
    model = get_model("remus100")
    sq, sq_h, final, nees, counts = [], [], [], [], []
    for i, offset in enumerate(OFFSETS):
        leader, follower = formation_truth(duration, offset)
        for seed in range(seeds):
            flight = fly(target_config(1000 * i + seed, relative), model, leader, follower, leader_offset)
            err = flight.relative_error()
            keep = np.arange(err.shape[0]) >= WARM_UP_S
            sq.append(np.sum(err[keep] ** 2, axis=1))
            sq_h.append(np.sum(err[keep, 0:2] ** 2, axis=1))
            final.append(np.linalg.norm(err[-1]))
            if not any(leader_offset):
                nees.append(flight.nees()[keep])
            counts.append(flight.counts)
    sq_all = np.concatenate(sq)
    out = {"rms_m": math.sqrt(float(sq_all.mean())), "rms_horizontal_m": math.sqrt(float(np.concatenate(sq_h).mean())),
           "p95_m": float(np.percentile(np.sqrt(sq_all), 95)), "final_mean_m": float(np.mean(final)),
           "final_max_m": float(np.max(final))}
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
    from vehicles.process import prepare

    prepare()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per geometry (three geometries)")
    ap.add_argument("--duration", type=float, default=600.0, help="s of each run")
    ap.add_argument("--ticks", type=int, default=5000, help="ticks of the CPU measurement")
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args(argv)
    print(f"CPU per tick (us, best of 3 over {args.ticks} ticks): {cpu(args.ticks)}")
    if not args.no_accuracy:
        for name, relative, off in (("relative fix", True, (0.0, 0.0, 0.0)),
                                    ("dead reckoning only", False, (0.0, 0.0, 0.0)),
                                    ("relative fix, leader believed 5 m off", True, (3.0, 4.0, 0.0))):
            res = accuracy(args.seeds, args.duration, relative, off)
            print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in res.items()))
    print("config:", msgspec.json.encode(target_config(0)).decode())


if __name__ == "__main__":
    main()
