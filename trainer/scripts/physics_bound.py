"""What the signals of a single-motor dataset allow: the best estimator linear in each 100 ms
window's mean torque current, acceleration and speed (rigid-body physics, F·r = K_t·i_q −
J·dω/dt − b·ω − c), fitted by least squares on the very windows it is scored on — an
optimistic bound, no model can be trained to it. Prints window RMSE, worst window and R1 pass
rate (within 20 N) against the label, as `trainer eval` scores them. A worst window far above
20 N here means the drive's measurements, not a training, miss the push (the sim-to-real
curve, BENCHMARKS.md). Needs numpy; reads the torque current from `motor_current_a` (signed:
a FOC drive's Iq).
Usage: python3 trainer/scripts/physics_bound.py DATASET_DIR"""
import json
import sys

import numpy as np

WINDOW = 100  # samples: the 100 ms of R1 at 1 kHz

directory = sys.argv[1]
manifest = json.load(open(f"{directory}/manifest.json"))
arrays = {a["name"]: a for a in manifest["arrays"]}


def channel(array, name):
    names = [c["name"] for c in arrays[array]["channels"]]
    return np.load(f"{directory}/{arrays[array]['file']}")[..., names.index(name)].astype(float)


speed = channel("inputs", "speed_rpm") * 2 * np.pi / 60
current = channel("inputs", "motor_current_a")
label = channel("truth", "label_n")
dt = 1.0 / manifest["sample_rate_hz"]
usable = speed.shape[1] // WINDOW * WINDOW


def windows(x):
    return x[:, :usable].reshape(x.shape[0], -1, WINDOW).mean(-1).ravel()


acceleration = np.gradient(speed, dt, axis=1)
regressors = np.stack(
    [windows(current), windows(acceleration), windows(speed), np.ones(windows(speed).size)], 1)
target = windows(label)
coefficients, *_ = np.linalg.lstsq(regressors, target, rcond=None)
error = regressors @ coefficients - target
print(json.dumps({
    "data": directory,
    "windows": int(error.size),
    "window_rmse_n": float(np.sqrt(np.mean(error**2))),
    "window_max_abs_err_n": float(np.max(np.abs(error))),
    "r1_pass_rate": float(np.mean(np.abs(error) <= 20.0)),
}))
