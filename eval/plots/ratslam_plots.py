#!/usr/bin/env python3
"""Figures of the paper from what ratslam-eval writes (matplotlib).

  ratslam_plots.py sweep SWEEP_CSV OUT_DIR [--shift K] [--adaptive JSON]
                                                         Fig. 3 heatmap, Fig. 4 ATE against landmarks,
                                                         with where adaptive thresholds end marked
  ratslam_plots.py trajectory RUN_DIR OUT_PNG            Fig. 5: the estimate coloured by its error
  ratslam_plots.py clusters OUT_PNG CSV [CSV ...] [--labels L ...]   Figs. 6-7 histograms
  ratslam_plots.py picture POINTS_CSV OUT_PNG            Fig. 2: clusters of 3x1 views
  ratslam_plots.py scaling BENCH_JSON OUT_PNG            local-view cost per frame against map size
  ratslam_plots.py growth BENCH_JSON OUT_PNG             what grows with the map: the experience map's
                                                         relaxation and solve, place recognition, the
                                                         landmark scan, against map size
  ratslam_plots.py mosaic OUT_PNG PNG... [--titles T ...] [--columns N]   figures side by side
  ratslam_plots.py places OUT_PNG JSON... [--labels L ...]   precision-recall of place recognition,
                                                         one panel per `ratslam-eval places --out` report

Called by `ratslam-eval` (sweep, plot); usable on its own. Reads CSV files, and the JSON of
`ratslam-bench --benchmark_out=FILE` for `scaling` and `growth`.
"""
import argparse
import csv
import json
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(text):
    if text in ("", "inf", "nan"):
        return math.inf if text == "inf" else None
    return float(text)


def save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sweep(args):
    rows = read_csv(args.csv)
    points = [(number(r["s_c"]), number(r["s_m"]), number(r["ate_mean"]), round(float(r["landmarks"]))) for r in rows]
    adaptive = None
    if args.adaptive:
        with open(args.adaptive) as f:
            adaptive = json.load(f)
    points = [p for p in points if p[2] is not None]
    if not points:
        sys.exit("no runs with an ATE in " + args.csv)
    s_c = sorted({p[0] for p in points})
    s_m = sorted({p[1] for p in points})
    worst = max(p[2] for p in points)
    grid = [[math.nan] * len(s_m) for _ in s_c]
    for c, m, ate, _ in points:
        grid[s_c.index(c)][s_m.index(m)] = ate / worst
    fig, ax = plt.subplots(figsize=(6, 5))
    # Each cell centred on its pair of thresholds.
    extent = None
    if len(s_m) > 1 and len(s_c) > 1:
        dm, dc = (s_m[-1] - s_m[0]) / (len(s_m) - 1), (s_c[-1] - s_c[0]) / (len(s_c) - 1)
        extent = (s_m[0] - dm / 2, s_m[-1] + dm / 2, s_c[0] - dc / 2, s_c[-1] + dc / 2)
    image = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto", extent=extent)
    fig.colorbar(image, ax=ax, label="mean ATE / largest mean ATE")
    if adaptive:
        ax.plot([adaptive["s_m"]], [adaptive["s_c"]], marker="*", color="red", markersize=16, markeredgecolor="white",
                linestyle="none", label=f"adaptive: {adaptive['landmarks']} landmarks, {adaptive['ate_mean']:.1f} m")
        ax.legend(loc="upper left", fontsize=8)
    runs = rows[0].get("runs", "1")
    if runs not in ("", "1"):
        ax.set_title(f"Mean absolute trajectory error over the thresholds ({runs} odometry seeds)", fontsize=9)
    ax.set_xlabel("recognition threshold s_m")
    ax.set_ylabel("creation threshold s_c")
    # A fine grid would put a label on every column, run together.
    ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=8))
    ax.tick_params(axis="x", labelrotation=30)
    if runs in ("", "1"):
        ax.set_title("Mean absolute trajectory error over the thresholds")
    save(fig, f"{args.out_dir}/sweep_ate.png")

    # Fig. 4: the diagonal (one threshold) and the diagonal shifted left by K steps.
    fig, ax = plt.subplots(figsize=(6, 4))
    diagonal = sorted((lm, ate) for c, m, ate, lm in points if m == c)
    ax.plot([d[0] for d in diagonal], [d[1] for d in diagonal], "o-", label="one threshold (s_m = s_c)")
    shifted = []
    for c, m, ate, lm in points:
        k = s_c.index(c)
        if k - args.shift >= 0 and abs(m - s_c[k - args.shift]) < 1e-9 and s_c[k - args.shift] in s_m:
            shifted.append((lm, ate))
    if shifted:
        shifted.sort()
        ax.plot([d[0] for d in shifted], [d[1] for d in shifted], "s-",
                label=f"two thresholds (s_m {args.shift} steps below s_c)")
    if adaptive:
        ax.plot([adaptive["landmarks"]], [adaptive["ate_mean"]], marker="*", color="red", markersize=14,
                linestyle="none", label="adaptive thresholds")
    ax.set_xscale("log")
    ax.set_xlabel("landmarks")
    ax.set_ylabel("mean ATE (m)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    save(fig, f"{args.out_dir}/sweep_landmarks.png")


def trajectory(args):
    rows = read_csv(f"{args.run_dir}/aligned.csv")
    if not rows:
        sys.exit(f"{args.run_dir}/aligned.csv is empty: the run had no ground truth")
    x = [float(r["x"]) for r in rows]
    y = [float(r["y"]) for r in rows]
    tx = [float(r["truth_x"]) for r in rows]
    ty = [float(r["truth_y"]) for r in rows]
    error = [float(r["error"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(tx, ty, "k--", lw=1, label="ground truth")
    segments = [[(x[i], y[i]), (x[i + 1], y[i + 1])] for i in range(len(x) - 1)]
    lines = LineCollection(segments, cmap="plasma", linewidths=2)
    lines.set_array([(error[i] + error[i + 1]) / 2 for i in range(len(x) - 1)])
    ax.add_collection(lines)
    fig.colorbar(lines, ax=ax, label="position error (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(args.title or "Estimated trajectory, aligned, coloured by error")
    ax.legend(loc="best")
    save(fig, args.out_png)


def clusters(args):
    labels = args.labels or [path for path in args.csv]
    columns = [("objects", "objects in the cluster"), ("nearest_other", "distance to the nearest object of another cluster"),
               ("mean_distance", "mean distance from the centre to its objects"), ("dunn", "Dunn index")]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for (column, title), ax in zip(columns, axes.flat):
        for path, label in zip(args.csv, labels):
            values = [number(r[column]) for r in read_csv(path)]
            values = [v for v in values if v is not None and math.isfinite(v)]
            if values:
                ax.hist(values, bins=30, alpha=0.5, label=label)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("clusters")
        ax.legend(fontsize=8)
    save(fig, args.out_png)


def picture(args):
    rows = read_csv(args.csv)
    if not rows or "v2" not in rows[0] or "v3" in rows[0]:
        sys.exit("the cluster picture needs 3x1 views (template_x_size 3, template_y_size 1)")
    # With global normalisation the three values of a view lie on a plane: draw that plane.
    def plane(r):
        a, b, c = float(r["v0"]), float(r["v1"]), float(r["v2"])
        return (a - b) / math.sqrt(2), (a + b - 2 * c) / math.sqrt(6)
    fig, ax = plt.subplots(figsize=(7, 6))
    members = [r for r in rows if r["kind"] == "frame" and r["cluster"] != ""]
    outliers = [r for r in rows if r["kind"] == "frame" and r["cluster"] == ""]
    centres = [r for r in rows if r["kind"] == "template"]
    if members:
        p = [plane(r) for r in members]
        ax.scatter([q[0] for q in p], [q[1] for q in p], c=[int(r["cluster"]) % 20 for r in members],
                   cmap="tab20", s=8)
    if outliers:
        p = [plane(r) for r in outliers]
        ax.scatter([q[0] for q in p], [q[1] for q in p], marker="+", c="k", s=20, label="no landmark")
    if centres:
        p = [plane(r) for r in centres]
        ax.scatter([q[0] for q in p], [q[1] for q in p], marker="*", c="r", s=60, label="landmarks (centroids)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(args.title or "Clusters of 3x1 views")
    ax.legend(loc="best")
    save(fig, args.out_png)


def scaling(args):
    """Microseconds per frame against templates in the map, one line per benchmark family."""
    with open(args.json) as f:
        benchmarks = json.load(f)["benchmarks"]
    series = {}
    for b in benchmarks:
        if b.get("run_type", "iteration") != "iteration" or "error_occurred" in b:
            continue
        name = b["name"]
        if name.startswith("BM_LocalViewNordland/"):
            # BM_LocalViewNordland/templates:N/novel:K
            fields = dict(part.split(":") for part in name.split("/")[1:])
            family = "BM_LocalViewNordland/novel" if fields["novel"] == "1" else "BM_LocalViewNordland"
            size = fields["templates"]
        else:
            family, _, size = name.rpartition("/")
            if family != "BM_LocalViewMatch/stlucia":
                continue
        scale = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}[b["time_unit"]]
        per_frame = b["real_time"] * scale
        if family.startswith("BM_LocalViewNordland"):
            per_frame = b["us_per_frame"]  # all 64 queries of an iteration, per frame
        series.setdefault(family, []).append((int(size), per_frame))
    if not series:
        sys.exit("no local-view benchmarks in " + args.json)
    labels = {
        "BM_LocalViewNordland": "Nordland (real views), places revisited",
        "BM_LocalViewNordland/novel": "Nordland (real views), new ground",
        "BM_LocalViewMatch/stlucia": "worst case: noise, nothing pruned (St Lucia 60x10)",
    }
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for family, points in sorted(series.items()):
        points.sort()
        ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", label=labels.get(family, family))
    sizes = sorted({p[0] for pts in series.values() for p in pts})
    # What a linear cost through the first worst-case point would be.
    if "BM_LocalViewMatch/stlucia" in series:
        n0, t0 = sorted(series["BM_LocalViewMatch/stlucia"])[0]
        ax.plot(sizes, [t0 * n / n0 for n in sizes], linestyle=":", color="grey", label="linear in the map")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("templates in the map")
    ax.set_ylabel("local-view matching, microseconds per frame")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    if args.title:
        ax.set_title(args.title)
    save(fig, args.out_png)


# growth: the benchmark families it draws, by name (the size is the /N or experiences:N
# field), and what each line is. Order is the legend's.
GROWTH_SERIES = [
    ("BM_Relax", "relaxation of the whole graph (the default), per experience action"),
    ("BM_RelaxAround/survey:0/region:1024", "relaxation of the 1,024 around the agent, per action"),
    ("BM_RelaxAround/survey:0/region:256", "relaxation of the 256 around the agent, per action"),
    ("BM_SolveLeastSquares/survey:0", "least-squares solve, per new closure link"),
    ("BM_PlaceLocaliseFrame", "place recognition, per frame (x: places)"),
    ("BM_LocalViewMatch/stlucia", "landmark scan, worst case, per frame (x: landmarks)"),
]


def growth_family(name):
    """(family, size) of a benchmark name, or None: BM_X/N, or BM_X/experiences:N/k:v..."""
    parts = name.split("/")
    if len(parts) < 2:
        return None
    if ":" not in parts[1]:
        return "/".join(parts[:-1]), int(parts[-1]) if parts[-1].isdigit() else None
    fields = [part.split(":", 1) for part in parts[1:]]
    size = next((int(v) for k, v in fields if k == "experiences"), None)
    rest = "/".join(f"{k}:{v}" for k, v in fields if k != "experiences")
    return (parts[0] + ("/" + rest if rest else "")), size


def growth(args):
    """Milliseconds per call against map size, one line per part of a frame that grows."""
    with open(args.json) as f:
        benchmarks = json.load(f)["benchmarks"]
    wanted = dict(GROWTH_SERIES)
    series = {}
    for b in benchmarks:
        if b.get("run_type", "iteration") != "iteration" or "error_occurred" in b:
            continue
        parsed = growth_family(b["name"])
        if parsed is None or parsed[0] not in wanted or parsed[1] is None:
            continue
        scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b["time_unit"]]
        series.setdefault(parsed[0], {}).setdefault(parsed[1], []).append(b["real_time"] * scale)
    if not series:
        sys.exit("no benchmark of " + ", ".join(wanted) + " in " + args.json)
    # Repetitions (--benchmark_repetitions): their median, as this machine drifts.
    series = {f: [(n, sorted(t)[len(t) // 2]) for n, t in sizes.items()] for f, sizes in series.items()}
    fig, ax = plt.subplots(figsize=(7.2, 4.6))
    for family, label in GROWTH_SERIES:
        if family not in series:
            continue
        points = sorted(series[family])
        linestyle = "--" if family.startswith(("BM_PlaceLocaliseFrame", "BM_LocalViewMatch")) else "-"
        ax.plot([p[0] for p in points], [p[1] for p in points], marker="o", linestyle=linestyle, label=label)
    if args.budget_ms:
        ax.axhline(args.budget_ms, color="grey", linestyle=":", label=f"{args.budget_ms:g} ms")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("map size: experiences (places, landmarks)")
    ax.set_ylabel("milliseconds per call")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=7)
    if args.title:
        ax.set_title(args.title)
    save(fig, args.out_png)


def mosaic(args):
    import matplotlib.image as mpimg
    n = len(args.pngs)
    columns = min(args.columns, n)
    rows = (n + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(5 * columns, 4.2 * rows), squeeze=False)
    titles = args.titles or [""] * n
    for ax in axes.flat:
        ax.axis("off")
    for ax, path, title in zip(axes.flat, args.pngs, titles):
        ax.imshow(mpimg.imread(path))
        ax.set_title(title, fontsize=11)
    save(fig, args.out_png)


def places(args):
    """Precision against recall, one curve per sequence length, one panel per report; the
    dots are where a localisation session calls itself localised."""
    reports = []
    for path in args.json:
        with open(path) as f:
            reports.append(json.load(f))
    labels = args.labels or args.json
    fig, axes = plt.subplots(1, len(reports), figsize=(5.2 * len(reports), 4.4), squeeze=False)
    for ax, report, label in zip(axes[0], reports, labels):
        for c in report["curves"]:
            points = c["curve"]
            if not points:
                continue
            recall = [0.0] + [p[0] for p in points]
            precision = [points[0][1]] + [p[1] for p in points]
            (line,) = ax.plot(recall, precision, lw=1.6,
                              label="%d frame%s: AP %.2f, R@99%% %.0f%%" % (
                                  c["sequence_length"], "" if c["sequence_length"] == 1 else "s",
                                  c["average_precision"], 100 * c["recall_at_99"]))
            if c["localised"] > 0 and c["queries"] > 0:
                ax.plot([c["localised_right"] / c["queries"]], [c["localised_right"] / c["localised"]], "o",
                        color=line.get_color())
        ax.axhline(0.99, color="0.6", lw=0.8, ls="--")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("recall (queries placed right)")
        ax.set_ylabel("precision")
        ax.set_title(label, fontsize=11)
        ax.legend(fontsize=8, loc="lower left")
        ax.grid(alpha=0.3)
    save(fig, args.out_png)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sweep")
    p.add_argument("csv")
    p.add_argument("out_dir")
    p.add_argument("--shift", type=int, default=4)
    p.add_argument("--adaptive")
    p.set_defaults(run=sweep)
    p = sub.add_parser("trajectory")
    p.add_argument("run_dir")
    p.add_argument("out_png")
    p.add_argument("--title")
    p.set_defaults(run=trajectory)
    p = sub.add_parser("clusters")
    p.add_argument("out_png")
    p.add_argument("csv", nargs="+")
    p.add_argument("--labels", nargs="+")
    p.set_defaults(run=clusters)
    p = sub.add_parser("picture")
    p.add_argument("csv")
    p.add_argument("out_png")
    p.add_argument("--title")
    p.set_defaults(run=picture)
    p = sub.add_parser("scaling")
    p.add_argument("json")
    p.add_argument("out_png")
    p.add_argument("--title")
    p.set_defaults(run=scaling)
    p = sub.add_parser("growth")
    p.add_argument("json")
    p.add_argument("out_png")
    p.add_argument("--title")
    p.add_argument("--budget-ms", type=float, help="draw a per-frame budget across the figure")
    p.set_defaults(run=growth)
    p = sub.add_parser("mosaic")
    p.add_argument("out_png")
    p.add_argument("pngs", nargs="+")
    p.add_argument("--titles", nargs="+")
    p.add_argument("--columns", type=int, default=3)
    p.set_defaults(run=mosaic)
    p = sub.add_parser("places")
    p.add_argument("out_png")
    p.add_argument("json", nargs="+")
    p.add_argument("--labels", nargs="+")
    p.set_defaults(run=places)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
