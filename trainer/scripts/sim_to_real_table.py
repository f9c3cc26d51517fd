"""Prints the sim-to-real curve's tables from sim_to_real_curve.sh's scores.jsonl (fixed point)
and bounds.jsonl (physics_bound.py): per user's robot, its physics bound, then per model the
robot's worst 100 ms window, window RMSE, R1 pass rate and false alarms, and over cases 1-6
the worst window, the lowest R1 pass rate and the share of samples flagged OUT_OF_RANGE."""
import json
import sys

rows = {}
for line in open(sys.argv[1]):
    r = json.loads(line)
    rows.setdefault(r["robot"], {}).setdefault(r["model"], {})[r["data"]] = r["eval"]["fixed"]
bounds = {b["robot"]: b for b in map(json.loads, open(sys.argv[2]))}

for robot, models in rows.items():
    b = bounds[robot]
    print(f"\n**{robot}** — physics bound (linear, fitted in-sample): worst window "
          f"{b['window_max_abs_err_n']:.1f} N, window RMSE {b['window_rmse_n']:.1f} N, "
          f"R1 pass {b['r1_pass_rate']:.3f}\n")
    print("| model | user's robot: worst window (N) | window RMSE (N) | R1 pass | false alarms "
          "| cases 1-6: worst window (N) | R1 pass (lowest) | flagged OUT_OF_RANGE |")
    print("|---|---:|---:|---:|---:|---|---:|---|")
    for model, sets in models.items():
        u = sets["user"]
        cases = [sets[f"s2r-case{n}"] for n in range(1, 7)]
        worst = [c["window_max_abs_err_n"] for c in cases]
        flagged = [c["out_of_range_rate"] for c in cases]
        print(f"| {model} | {u['window_max_abs_err_n']:.1f} | {u['window_rmse_n']:.1f} | "
              f"{u['r1_pass_rate']:.3f} | {u['false_alarm_rate']:.3f} | "
              f"{min(worst):.1f}-{max(worst):.1f} | "
              f"{min(c['r1_pass_rate'] for c in cases):.3f} | "
              f"{min(flagged):.0%}-{max(flagged):.0%} |")
