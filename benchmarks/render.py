"""Render the benchmark figures of README.md and docs/ from benchmarks/results.json, the accuracy figures
from the committed study summaries (benchmarks/render_studies.py), and README's table of named choices
from their registries, so that two pages can no longer disagree (one number, one source).

    python benchmarks/run.py               # measure: writes benchmarks/results.json
    python benchmarks/render.py            # rewrite every rendered block from it
    python benchmarks/render.py --check    # exit 1 naming the pages whose blocks differ (a test runs it)

A rendered block sits between ``<!-- rendered: NAME -->`` and ``<!-- /rendered: NAME -->`` in its page;
everything outside the markers is prose and is left alone.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results.json"
ROBOTS = ("paper-4rrr", "3rrr-120", "4rrr-asym")  # the shipped robots, in the benchmarks' order


def n(x: float) -> str:
    """A rate or count as the pages print it: 1.6 M, 248,000, 1,933."""
    if x >= 1e6:
        return f"{x / 1e6:.1f} M"
    if x >= 1e5:
        return f"{round(x, -3):,.0f}"
    return f"{x:,.0f}"


def s(x: float) -> str:
    """Seconds: 0.33 s, 13.2 s, 387 s."""
    return f"{x:.2f} s" if x < 1 else f"{x:.1f} s" if x < 100 else f"{x:,.0f} s"


def e(x: float) -> str:
    """A small magnitude: 2.8e-6."""
    mant, exp = f"{x:.1e}".split("e")
    return f"{mant}e{int(exp)}"


def ms(x: float) -> str:
    return f"{x * 1e3:.0f} ms"


def _kin(r: dict, name: str) -> float:
    return next(x["poses_per_s"] for x in r["kinematics"]["results"] if x["name"] == name)


def _env(r: dict, robot: str, backend: str) -> float:
    return next(x["steps_per_s"] for x in r["env"]["throughput"] if x["robot"] == robot and x["backend"] == backend)


def _sim(r: dict, robot: str, step_mm: float) -> dict:
    return next(x for x in r["sim"]["results"] if x["robot"] == robot and x["step_mm"] == step_mm)


def _sim_err(r: dict) -> tuple[float, float]:
    rows = r["sim"]["results"]
    return max(x["max_err_xy_mm"] for x in rows), max(x["max_err_phi_rad"] for x in rows)


def _rows(r: dict, detail: bool) -> list[tuple[str, str, str]]:
    c, rep, tr, rl = r["calibration"], r["report"], r["train_residual"], r["train_rl"]
    fwd = [_kin(r, k) for k in ("forward servo", "forward servo 3rrr-120", "forward servo 4rrr-asym")]
    link = [_kin(r, k) for k in ("forward link", "forward link 3rrr-120", "forward link 4rrr-asym")]
    err_xy, err_phi = _sim_err(r)
    sims = {rb: (_sim(r, rb, 1.0)["median_ms"], _sim(r, rb, 20.0)["median_ms"]) for rb in ROBOTS}
    env = {(rb, b): _env(r, rb, b) for rb in ROBOTS for b in ("pymunk", "analytic")}
    if detail:
        kin = (
            f"paper 4RRR {n(fwd[0])} / {n(link[0])} poses/s; 3RRR {n(fwd[1])} / {n(link[1])}; asymmetric 4RRR "
            f"{n(fwd[2])} / {n(link[2])}; `inverse` {n(_kin(r, 'inverse'))}/s; Je_W {n(_kin(r, 'transfer_matrix Je_W'))}/s"
        )
        sim = (
            f"median paper {sims['paper-4rrr'][0]:.2f} / {sims['paper-4rrr'][1]:.2f} ms, 3RRR {sims['3rrr-120'][0]:.2f} / "
            f"{sims['3rrr-120'][1]:.2f} ms, asymmetric 4RRR {sims['4rrr-asym'][0]:.2f} / {sims['4rrr-asym'][1]:.2f} ms "
            f"(p90 ≤ {max(x['p90_ms'] for x in r['sim']['results']):.2f} ms); vs `forward` ≤ {e(err_xy)} mm, {e(err_phi)} rad"
        )
        cal = (
            f"paper {s(c['cli_calibrate_wall_s'])}, 3RRR {s(c['3rrr_cli_calibrate_wall_s'])} (identify: paper "
            f"{ms(c['identify_paper_s'])}, ours {ms(c['identify_geometric_s'])}); 10⁴ / 10⁶ poses: identify "
            f"{s(c['identify_10000_poses_s'])} / {s(c['identify_1000000_poses_s'])}, peak "
            f"{c['identify_10000_poses_peak_rss_mb']:.0f} MB / {c['identify_1000000_poses_peak_rss_mb'] / 1024:.1f} GB"
        )
        comp = (
            f"paper {n(c['compensate_geometric_poses_per_s'])} poses/s geometric, {n(c['compensate_geometric+idw_poses_per_s'])} "
            f"geometric + IDW; 3RRR {n(c['3rrr_compensate_geometric_poses_per_s'])}, {n(c['3rrr_compensate_geometric+idw_poses_per_s'])}"
        )
        steps = (
            f"`FourRRR-v0` {n(env['paper-4rrr', 'pymunk'])} / {n(env['paper-4rrr', 'analytic'])} steps/s; `PlanarRRR-v0` "
            f"3RRR {n(env['3rrr-120', 'pymunk'])} / {n(env['3rrr-120', 'analytic'])}, asymmetric 4RRR "
            f"{n(env['4rrr-asym', 'pymunk'])} / {n(env['4rrr-asym', 'analytic'])}"
        )
    else:
        kin = f"{n(fwd[0])} / {n(fwd[1])} / {n(fwd[2])} poses/s"
        sim = (
            f"median {sims['paper-4rrr'][0]:.2f} / {sims['paper-4rrr'][1]:.2f} ms (3RRR {sims['3rrr-120'][0]:.2f} / "
            f"{sims['3rrr-120'][1]:.2f}), within {e(err_xy)} mm of `forward`"
        )
        cal = (
            f"{s(c['cli_calibrate_wall_s'])} CLI; identify {s(c['identify_10000_poses_s'])} / "
            f"{s(c['identify_1000000_poses_s'])}, {c['identify_10000_poses_peak_rss_mb']:.0f} MB / "
            f"{c['identify_1000000_poses_peak_rss_mb'] / 1024:.1f} GB"
        )
        comp = (
            f"{n(c['compensate_geometric_poses_per_s'])} poses/s geometric, "
            f"{n(c['compensate_geometric+idw_poses_per_s'])} geometric + IDW"
        )
        steps = (
            f"{n(env['paper-4rrr', 'pymunk'])} / {n(env['3rrr-120', 'pymunk'])} steps/s pymunk, "
            f"{n(env['paper-4rrr', 'analytic'])} / {n(env['3rrr-120', 'analytic'])} analytic"
        )
    return [
        (
            "batched `forward`, 100,000 poses"
            + (", servo / link model" if detail else ": paper 4RRR / 3RRR / asymmetric 4RRR"),
            kin,
            "≥ 100,000",
        ),
        ("pymunk `move`, 1 mm / 20 mm", sim, "≤ 2 ms at ≤ 0.1 µm"),
        ("`fourrrr calibrate`, 48 poses, CLI wall; 10⁴ / 10⁶ poses", cal, "≤ 1 s"),
        ("`compensate`, batched", comp, "≥ 100,000"),
        (
            "`FourRRR-v0` / `PlanarRRR-v0` steps, pymunk / analytic (resets included)",
            steps,
            f"≥ {r['env']['target_steps_per_s']}",
        ),
        _vector_row(r["vector_env"]),
        (
            "`python training/train_residual.py` (with its cross-validation)",
            f"{s(tr['wall_s'])} end to end",
            f"≤ {tr['limit_s']} s",
        ),
        _large_row(r["large_campaign"], detail),
        ("`python training/train_rl.py` (3 seeds × 20,000 steps)", s(rl["wall_s"]), f"≤ {rl['limit_s'] // 60} min"),
        (
            f"`{rep['command']}`",
            f"{s(rep['wall_s'])} from an empty cache, {s(rep['resumed_wall_s'])} resumed",
            f"≤ {rep['limit_s'] // 60} min",
        ),
    ] + ([_engines_row(rep["engines"])] if detail and "engines" in rep else [])


def _vector_row(v: dict) -> tuple[str, str, str]:
    one = {row["num_envs"]: row["steps_per_s"] for row in v["throughput"] if row.get("workers", 1) == 1}
    many = [row for row in v["throughput"] if row.get("workers", 1) > 1]
    aim_n = v.get("aim_num_envs", max(one))
    fig = (
        " / ".join(n(one[k]) for k in sorted(one))
        + f" robot steps/s ({one[aim_n] / v['single_steps_per_s']:.0f}× one env at N = {aim_n})"
    )
    if "numpy_path" in v and any(row.get("compiled") for row in v["throughput"]):  # numpy's beside it
        fig += f", compiled (numba; the numpy path: {n(v['numpy_path']['steps_per_s'])} at N = {aim_n})"
    if many:  # the rows in several processes (sharded.py): N = aim's and the largest
        w = many[0]["workers"]
        sharded = {row["num_envs"]: row["steps_per_s"] for row in many}
        fig += f"; in {w} processes (`workers={w}`) " + ", ".join(
            f"N = {k}: {n(sharded[k])}" for k in sorted(sharded) if k >= aim_n
        )
    return (
        f'vector env `make_vec("FourRRR-v0", num_envs=N)`, analytic, N = {" / ".join(map(str, sorted(one)))}',
        fig,
        f"≥ {v['aim_steps_per_s']:,} at N = {aim_n}",
    )


def _large_row(big: dict, detail: bool) -> tuple[str, str, str]:
    fig = f"{s(big['train_residual_s'])}, peak {big['train_residual_peak_mb']:.0f} MB"
    if detail:
        fig += (
            f"; `fourrrr calibrate` {s(big['calibrate_s'])} ({big['calibrate_peak_mb']:.0f} MB), `compensate` of "
            f"{big['rows']:,} targets {s(big['compensate_s'])}"
        )
    return (
        f"`train_residual.py --measurements`, a {big['rows']:,}-row CSV, {big['cores']} cores",
        fig,
        f"≤ {big['limit_s'] // 60} min",
    )


def _engines_row(eng: dict) -> tuple[str, str, str]:
    return (
        f"`fourrrr report --quick --robots 2`, local pool / {eng['workers']}-worker Dask `LocalCluster`",
        f"{s(eng['local']['study_wall_s'])} / {s(eng['dask']['study_wall_s'])}: ratio {eng['ratio']:.2f}, "
        f"{eng['overhead_per_job_s']:+.2f} s per job",
        "—",
    )


def _table(rows: list[tuple[str, str, str]]) -> str:
    return "\n".join(
        ["| benchmark | figure | target |", "|---|---|---|", *(f"| {a} | {b} | {c} |" for a, b, c in rows)]
    )


def env_table(r: dict) -> str:
    acc = {x["robot"]: x["max_dxy_mm"] for x in r["env"]["accuracy"]}
    lines = ["| robot | pymunk steps/s | analytic steps/s | pymunk vs analytic pose (200 steps) |", "|---|---|---|---|"]
    for rb in ROBOTS:
        name = f"{rb} (`FourRRR-v0`)" if rb == "paper-4rrr" else rb
        lines.append(f"| {name} | {n(_env(r, rb, 'pymunk'))} | {n(_env(r, rb, 'analytic'))} | {e(acc[rb])} mm |")
    return "\n".join(lines)


def vector_table(r: dict) -> str:
    v = r["vector_env"]
    single = v["single_steps_per_s"]
    lines = [
        "| robots N | backend | processes | robot steps/s | × one `gym.make` env |",
        "|---|---|---|---|---|",
        f"| 1 (`gym.make`) | analytic | 1 | {n(single)} | 1 |",
    ]
    for row in [*v["throughput"], *([v["numpy_path"]] if "numpy_path" in v else []), v["pymunk"]]:
        form = (
            ("batched, compiled" if row.get("compiled") else "batched, numpy") if row["batched"] else "sub-envs in turn"
        )
        lines.append(
            f"| {row['num_envs']} | {row['backend']}, {form} | {row.get('workers', 1)} | {n(row['steps_per_s'])} "
            f"| {row['steps_per_s'] / single:.1f} |"
        )
    eq = v["equality"]
    lines.append("")
    lines.append(
        f"Against {eq['num_envs']} single envs over two episodes: observations and flags identical "
        f"({eq['obs_flags_identical']}), rewards within {e(eq['max_reward_diff'])}, poses within "
        f"{e(eq['max_pose_diff_mm'])} mm. The issue's aim: ≥ {v['aim_steps_per_s']:,} steps/s at N = "
        f"{v.get('aim_num_envs', 256)} and "
        f"≥ {v['aim_speedup']:.0f}× one env."
    )
    return "\n".join(lines)


def tasks_table(r: dict) -> str:
    t = r["tasks"]
    seeds = len(t["config"]["seeds"])
    lines = [
        "| task | robot, preset | target-only floor (µm) | same-path floor (µm) | ratio | oracle-tracking floor (µm) |",
        "|---|---|---|---|---|---|",
    ]
    drifts = []
    for row in t["tasks"]:
        oracle = f"{row['oracle_um']:.2f} ± {row['oracle_se_um']:.2f}" if "oracle_um" in row else "—"
        lines.append(
            f"| `{row['task']}` | {row['robot']}, `{row['preset']}` | {row['target_only_um']:.2f} ± "
            f"{row['target_only_se_um']:.2f} | {row['same_path_um']:.2f} ± {row['same_path_se_um']:.2f} | "
            f"{row['target_only_um'] / row['same_path_um']:.2f} | {oracle} |"
        )
        if "drift_rms_um" in row:
            drifts.append(
                f"`{row['task']}`'s drift moves P1..P8 by {row['drift_rms_um']:.1f} ± {row['drift_rms_se_um']:.1f} µm RMS"
            )
    lines.append("")
    lines.append(
        f"RMS true |δxy| at P1..P8 with the nominal base, {t['config']['backend']} backend, mean ± SE over {seeds} seeds"
        + ("; " + "; ".join(drifts) if drifts else "")
        + "."
    )
    return "\n".join(lines)


def report_line(r: dict) -> str:
    rep = r["report"]
    return (
        f"From an empty cache `{rep['command']}` takes {s(rep['wall_s'])} on 2 cores, and "
        f"{s(rep['resumed_wall_s'])} when every job is cached ([Benchmarks](benchmarks.md))."
    )


def choices_table(r: dict) -> str:
    """The named choices of the commands, from their registries (not from the results)."""
    from fourrrr.compensation.registry import calibration_method_help
    from fourrrr.measure.choices import plan_help
    from fourrrr.rl.algos import ALGOS
    from fourrrr.robots.presets import BACKENDS, PRESETS

    code = lambda names: ", ".join(f"`{k}`" for k in names)  # noqa: E731
    return "\n".join(
        [
            "| option | choices |",
            "|---|---|",
            f"| `--plan` | {plan_help()} |",
            f"| `--preset` | {code(PRESETS)} |",
            f"| `--backend` | {code(BACKENDS)} |",
            f"| `fourrrr calibrate --method` | {calibration_method_help('`')} |",
            f"| `train_rl.py --algorithm` | {code(ALGOS)} |",
        ]
    )


#: (page, block name) -> what renders it from the results
BLOCKS: dict[tuple[str, str], Callable[[dict], str]] = {
    ("README.md", "benchmarks"): lambda r: _table(_rows(r, detail=False)),
    ("docs/benchmarks.md", "benchmarks"): lambda r: _table(_rows(r, detail=True)),
    ("docs/environment.md", "env-speed"): env_table,
    ("docs/environment.md", "vector-speed"): vector_table,
    ("docs/environment.md", "tasks"): tasks_table,
    ("docs/reports.md", "report-time"): report_line,
    ("README.md", "choices"): choices_table,
}


def rendered(text: str, name: str, body: str, page: str) -> str:
    pat = re.compile(rf"(<!-- rendered: {re.escape(name)} -->\n)(.*?)(\n<!-- /rendered: {re.escape(name)} -->)", re.S)
    if not pat.search(text):
        raise SystemExit(f"{page}: no block '<!-- rendered: {name} -->' ... '<!-- /rendered: {name} -->'")
    return pat.sub(lambda m: m.group(1) + body + m.group(3), text, count=1)


def _studies():
    """benchmarks/render_studies.py, the accuracy blocks (a sibling file, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("render_studies", Path(__file__).with_name("render_studies.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv: list[str] | None = None) -> int:
    studies = _studies()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a page differs from the results")
    ap.add_argument("--results", default=str(RESULTS), help="the benchmarks' figures (JSON)")
    ap.add_argument(
        "--source",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help=f"read a study source from FILE instead (names: {', '.join(studies.SOURCES)})",
    )
    args = ap.parse_args(argv)
    paths = {k: ROOT / v for k, v in studies.SOURCES.items()}
    for item in args.source:
        name, sep, file = item.partition("=")
        if not sep or name not in paths:
            ap.error(f"--source {item!r}: expected NAME=FILE, NAME one of {', '.join(paths)}")
        paths[name] = Path(file)
    results = json.loads(Path(args.results).read_text())
    sources = {k: json.loads(p.read_text(encoding="utf-8")) for k, p in paths.items()}
    blocks = {key: (lambda _s, fn=fn: fn(results)) for key, fn in BLOCKS.items()}
    blocks.update({key: (lambda s, fn=fn: fn(s)) for key, (_, fn) in studies.BLOCKS.items()})
    stale = []
    for (page, name), render in blocks.items():
        path = ROOT / page
        old = path.read_text()
        new = rendered(old, name, render(sources), page)
        if new != old:
            stale.append(f"{page} ({name})")
            if not args.check:
                path.write_text(new)
    if stale:
        print(("differs from the results: " if args.check else "rewrote: ") + ", ".join(stale))
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
