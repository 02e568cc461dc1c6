#!/usr/bin/env python3
"""Side-by-side markdown table: rlschool_closed_loop.py --json results against `wac eval --out`
reports (report.json), one pair per policy.

    python rlschool_table.py LABEL=RLSCHOOL.json:WAC_DIR/report.json[:MODEL] ...
    python rlschool_table.py paired:LABEL=PAIRED.json ...   # a --starts-from result
    python rlschool_table.py ratio:LABEL=POLICY.json:PID.json:WAC_DIR/report.json ...

MODEL picks the model of the report by name (default: the first that is not `pid`; `pid` for
the PID's row). Only the standard library is used.
"""

import json
import math
import sys


def wac_row(path, model):
    with open(path) as fh:
        r = json.load(fh)
    ms = r["models"]
    if model:
        m = next(m for m in ms if m["name"] == model)
    else:
        m = next(m for m in ms if m["name"] != "pid")
    mm = m["metrics"]
    dev = mm["steady"]["deviation"]
    full = mm["full"]["deviation"]
    return {
        "episodes": mm["episodes"], "crashes": mm["crashes"],
        "mean_abs": [dev[a]["mean_abs"] for a in "xyz"],
        "max_abs": [dev[a]["max_abs"] for a in "xyz"],
        "max_all": [full[a]["max_abs"] for a in "xyz"],
        "tib": mm["time_in_band"], "hold": mm["horizontal_hold"],
        "success": mm["hover_success"], "ok_eps": mm["successful_episodes"],
        "ret": mm["mean_return"], "ret_sd": mm["std_return"], "se": None,
    }


def rls_row(path):
    with open(path) as fh:
        m = json.load(fh)
    per = m["per_episode"]
    se = []
    for k in range(3):
        v = [p["mean_abs"][k] for p in per if not math.isnan(p["mean_abs"][k])]
        mu = sum(v) / len(v)
        sd = math.sqrt(sum((x - mu) ** 2 for x in v) / max(len(v) - 1, 1))
        se.append(sd / math.sqrt(len(v)))
    return {
        "episodes": m["episodes"], "crashes": m["crashes"],
        "mean_abs": m["steady"]["mean_abs"], "max_abs": m["steady"]["max_abs"],
        "max_all": m["max_abs_all_steps"], "tib": m["time_in_band"],
        "hold": m["horizontal_hold"], "success": m["hover_success"],
        "ok_eps": m["successful_episodes"], "ret": m["mean_return"], "ret_sd": m["std_return"],
        "se": se,
    }


def paired_rows(path):
    """A --starts-from result: (RLSchool row, wac row, largest position gap or None)."""
    with open(path) as fh:
        m = json.load(fh)
    rows = []
    for side in ("rlschool", "wac"):
        x = m[side]
        rows.append({
            "episodes": x["episodes"], "crashes": x["crashes"],
            "mean_abs": x["steady"]["mean_abs"], "max_abs": x["steady"]["max_abs"],
            "max_all": x["max_abs_all_steps"], "tib": x["time_in_band"],
            "hold": x["horizontal_hold"], "success": x["hover_success"],
            "ok_eps": x["successful_episodes"], "ret": x["mean_return"],
            "ret_sd": x["std_return"], "se": None,
        })
    gaps = m["rlschool"].get("position_gap")
    gap = max(g["max_all"] for g in gaps) if gaps else None
    return rows[0], rows[1], gap


def fmt(label, sim, r):
    f3 = lambda v: " / ".join(f"{x:.4f}" for x in v)  # noqa: E731
    f2 = lambda v: " / ".join(f"{x:.3f}" for x in v)  # noqa: E731
    se = f" (+- {f3(r['se'])})" if r["se"] else ""
    return (f"| {label} | {sim} | {r['crashes']}/{r['episodes']} | {f3(r['mean_abs'])}{se} | "
            f"{f2(r['max_abs'])} | {f2(r['max_all'])} | {100 * r['tib']:.1f}% | "
            f"{100 * r['hold']:.1f}% | {'yes' if r['success'] else 'no'} ({r['ok_eps']}) | "
            f"{r['ret']:.0f} +- {r['ret_sd']:.0f} |")


def main():
    print("| policy | simulator | crashes | mean \\|dev\\| x / y / z, steps 201-1000 (m) "
          "(+- s.e. over episodes) | max \\|dev\\| x / y / z, 201-1000 (m) | max \\|dev\\|, "
          "all steps (m) | time in band | horizontal hold | hover success (episodes) | "
          "return |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios = [a for a in sys.argv[1:] if a.startswith("ratio:")]
    for arg in sys.argv[1:]:
        if arg.startswith("ratio:"):
            continue
        label, rest = arg.split("=", 1)
        if label.startswith("paired:"):
            a, b, gap = paired_rows(rest)
            g = f", largest position gap {gap:.1e} m" if gap is not None else ""
            print(fmt(label[7:], f"RLSchool 1.0.3, wac's starts{g}", a))
            print(fmt(label[7:], "wac eval (its log)", b))
            continue
        parts = rest.split(":")
        rls, wac = parts[0], parts[1]
        model = parts[2] if len(parts) > 2 else None
        print(fmt(label, "RLSchool 1.0.3", rls_row(rls)))
        print(fmt(label, "wac eval", wac_row(wac, model)))
    if ratios:
        ratio_table(ratios)


def ratio_table(args):
    """ratio:LABEL=POLICY.json:PID.json:WAC_DIR/report.json: the policy's mean |dev| over the
    PID's on the same starts, in RLSchool (both --json runs) and in `wac eval` (the report's
    model and its `pid` row)."""
    print()
    print("| policy | mean \\|dev\\| / PID's, x / y / z: RLSchool (its starts) | "
          "`wac eval` (its starts) |")
    print("| --- | --- | --- |")
    for arg in args:
        label, rest = arg[6:].split("=", 1)
        pol, pid, wac = rest.split(":")
        a, b = rls_row(pol), rls_row(pid)
        c, d = wac_row(wac, None), wac_row(wac, "pid")
        r1 = " / ".join(f"{x / y:.2f}" for x, y in zip(a["mean_abs"], b["mean_abs"]))
        r2 = " / ".join(f"{x / y:.2f}" for x, y in zip(c["mean_abs"], d["mean_abs"]))
        print(f"| {label} | {r1} | {r2} |")


if __name__ == "__main__":
    main()
