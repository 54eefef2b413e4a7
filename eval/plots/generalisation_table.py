#!/usr/bin/env python3
"""The tables of scripts/generalisation.sh, in Markdown, from what it wrote.

  generalisation_table.py RESULTS_DIR > table.md

Reads RESULTS_DIR/routes.txt (name|description per line) and, per route,
NAME/{kitti_sim_one_threshold,kitti_sim_two_threshold,kitti_sim_adaptive}/summary.json
(ratslam-eval run --odometry-seeds) and NAME/sweep/{sweep.csv,adaptive.json}. Standard
library only.
"""
import csv
import json
import math
import os
import statistics
import sys

CONFIGS = {"one": "kitti_sim_one_threshold", "two": "kitti_sim_two_threshold", "adaptive": "kitti_sim_adaptive"}


def load(path):
    with open(path) as f:
        return json.load(f)


def spread(runs, key, field):
    values = [r[key][field] for r in runs if r.get(key)]
    if not values:
        return math.nan, math.nan
    return statistics.mean(values), statistics.pstdev(values)


def ms(pair, digits=1):
    mean, std = pair
    return "-" if math.isnan(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def route_results(out, name):
    result = {}
    for label, config in CONFIGS.items():
        path = os.path.join(out, name, config, "summary.json")
        if os.path.exists(path):
            summary = load(path)
            runs = summary["runs"]
            result[label] = {
                "landmarks": statistics.mean(r["landmarks"] for r in runs),
                "online": spread(runs, "ate", "mean"),
                "online_median": spread(runs, "ate", "median"),
                "online_max": spread(runs, "ate", "max"),
                "map": spread(runs, "map_ate", "mean"),
                "map_median": spread(runs, "map_ate", "median"),
                "map_max": spread(runs, "map_ate", "max"),
                "odometry": spread(runs, "odometry_ate", "mean"),
                "loops": statistics.mean(r["loop_closures"] for r in runs),
                "revisits": [r["revisits"] for r in runs if r.get("revisits")],
                "s_c": runs[0]["thresholds"]["s_c"],
                "s_m": runs[0]["thresholds"]["s_m"],
            }
    sweep_csv = os.path.join(out, name, "sweep", "sweep.csv")
    if os.path.exists(sweep_csv):
        with open(sweep_csv, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["ate_mean"]]
        result["sweep"] = [(float(r["s_c"]), float(r["s_m"]), float(r["landmarks"]), float(r["ate_mean"]),
                            float(r["ate_mean_std"] or 0)) for r in rows]
    adaptive_json = os.path.join(out, name, "sweep", "adaptive.json")
    if os.path.exists(adaptive_json):
        result["marked"] = load(adaptive_json)
    return result


def verdict(text, r, label="adaptive"):
    """The issue's target for system `label`, said plainly; a route whose description says
    "no revisit" has none."""
    if not all(k in r for k in ("one", label)):
        return "-"
    one, system = r["one"], r[label]
    odometry = system["odometry"][0]
    if "no revisit" in text:
        return "no false closure raises the error" if system["online"][0] <= odometry + 1e-6 else \
            f"**above odometry alone** ({system['online'][0]:.1f} > {odometry:.1f})"
    fewer = one["landmarks"] / max(system["landmarks"], 1)
    worse = system["online"][0] / one["online"][0] - 1
    parts = [f"{fewer:.1f}x fewer", f"{worse * 100:+.0f}% ATE"]
    if system["online"][0] >= odometry - 1e-6:
        parts.append("no better than odometry")
    met = fewer >= 3 and worse <= 0.10 and system["online"][0] < odometry - 1e-6
    return ("met: " if met else "**missed**: ") + ", ".join(parts)


def main():
    out = sys.argv[1]
    with open(os.path.join(out, "routes.txt")) as f:
        routes = [line.rstrip("\n").split("|", 1) for line in f if "|" in line]
    results = {name: route_results(out, name) for name, _ in routes}

    print("Mean ATE of the online poses over 5 odometry seeds (m, mean ± std); landmarks; the target: at least 3x")
    print("fewer landmarks than one threshold at 0.05 and a mean ATE at most 10% above its, better than odometry")
    print("alone; on routes with no revisit, no false closure that lifts the error above odometry alone.\n")
    print("| route | odometry alone | one threshold 0.05 | one threshold, best (sweep) | two thresholds 0.10 / 0.05 |"
          " adaptive (s_c / s_m at the end) | target, adaptive | target, fixed pair |")
    print("|---|---|---|---|---|---|---|---|")
    for name, text in routes:
        r = results[name]
        if "adaptive" not in r:
            continue
        cells = [f"{name}: {text}", ms(r["adaptive"]["odometry"])]
        for label in ("one",):
            cells.append(f"{ms(r[label]['online'])} ({r[label]['landmarks']:.0f})" if label in r else "-")
        diagonal = [p for p in r.get("sweep", []) if abs(p[0] - p[1]) < 1e-9]
        if diagonal:
            best = min(diagonal, key=lambda p: p[3])
            cells.append(f"{best[3]:.1f} ± {best[4]:.1f} ({best[2]:.0f}) at {best[0]:.2f}")
        else:
            cells.append("-")
        cells.append(f"{ms(r['two']['online'])} ({r['two']['landmarks']:.0f})" if "two" in r else "-")
        a = r["adaptive"]
        cells.append(f"{ms(a['online'])} ({a['landmarks']:.0f}; {a['s_c']:.3f} / {a['s_m']:.3f})")
        cells.append(verdict(text, r))
        cells.append(verdict(text, r, "two"))
        print("| " + " | ".join(cells) + " |")

    print("\nThe final map as kept (least-squares poses at the end of the run) and the online poses in full: mean,")
    print("median and max of the ATE, each the mean over the 5 seeds (m).\n")
    print("| route | system | landmarks | loop closures | online mean | online median | online max |"
          " map mean | map median | map max |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, _ in routes:
        r = results[name]
        for label, title in (("one", "one threshold 0.05"), ("two", "two thresholds 0.10 / 0.05"),
                             ("adaptive", "adaptive")):
            if label not in r:
                continue
            x = r[label]
            print(f"| {name} | {title} | {x['landmarks']:.0f} | {x['loops']:.0f} | {ms(x['online'])} | "
                  f"{x['online_median'][0]:.1f} | {x['online_max'][0]:.1f} | {ms(x['map'])} | "
                  f"{x['map_median'][0]:.1f} | {x['map_max'][0]:.1f} |")

    print("\nHow each system answers the frames that come back to a place (ground truth: within 3 m and 30 degrees")
    print("of a frame 30 s or more earlier), over the 5 seeds: the share matched to a landmark of that place made")
    print("30 s or more before (within 10 m) / left in the gap between the thresholds; and of all matches to")
    print("landmarks made 30 s or more before, the share that named another place (over 20 m away).\n")
    print("| route | revisiting frames | one threshold 0.05 | two thresholds 0.10 / 0.05 | adaptive |")
    print("|---|---|---|---|---|")
    for name, text in routes:
        r = results[name]
        if "no revisit" in text or not all(r.get(k, {}).get("revisits") for k in CONFIGS):
            continue
        frames = statistics.mean(x["frames"] for x in r["adaptive"]["revisits"])
        cells = [name, f"{frames:.0f}"]
        for label in CONFIGS:
            v = r[label]["revisits"]
            share = lambda key: sum(x[key] for x in v) / max(sum(x["frames"] for x in v), 1)
            recognitions = sum(x["recognitions"] for x in v)
            false = f"{sum(x['false_recognitions'] for x in v) / recognitions:.1%} false" if recognitions else \
                "no recognition"
            cells.append(f"{share('matched_right'):.0%} / {share('in_gap'):.0%}; {false}")
        print("| " + " | ".join(cells) + " |")

    print("\nWhere the adaptive mode lands on each route's (s_c, s_m) sweep (the same 5 seeds): the sweep's best pair,")
    print("its best pair with at least 3x fewer landmarks than one threshold at 0.05, and the share of those")
    print("sparse pairs whose mean ATE the adaptive mode's beats.\n")
    print("| route | best pair (landmarks, ATE) | best sparse pair | adaptive (landmarks, ATE) | sparse pairs beaten |")
    print("|---|---|---|---|---|")
    for name, _ in routes:
        r = results[name]
        if "sweep" not in r or "marked" not in r or "one" not in r:
            continue
        best = min(r["sweep"], key=lambda p: p[3])
        sparse = [p for p in r["sweep"] if p[2] * 3 <= r["one"]["landmarks"]]
        m = r["marked"]
        cell = lambda p: f"{p[0]:.2f} / {p[1]:.2f} ({p[2]:.0f}, {p[3]:.1f} m)"
        beaten = f"{100 * sum(p[3] > m['ate_mean'] for p in sparse) / len(sparse):.0f}% of {len(sparse)}" \
            if sparse else "-"
        print(f"| {name} | {cell(best)} | {cell(min(sparse, key=lambda p: p[3])) if sparse else '-'} | "
              f"{m['s_c']:.3f} / {m['s_m']:.3f} ({m['landmarks']}, {m['ate_mean']:.1f} m) | {beaten} |")


if __name__ == "__main__":
    main()
