#!/usr/bin/env python
"""Hostile-input battery against the fourrrr CLI and training scripts: each case one subprocess;
records exit code, stderr line count, traceback, files created/changed."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
W = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="fourrrr-battery-"))
shutil.rmtree(W, ignore_errors=True)
W.mkdir(parents=True)


def run(args, cwd=W, timeout=120):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(
        [PY, "-m", "fourrrr.cli", *args] if args[0] != "script" else [PY, *args[1:]],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def snap():
    out = {}
    for p in W.rglob("*"):
        if p.is_symlink():
            out[str(p)] = ("link", os.readlink(p))
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_fifo():
            out[str(p)] = "fifo"
    return out


# fixtures
r = run(["measure", "--backend", "analytic", "--no-progress", "-o", "good.csv"])
assert r.returncode == 0, r.stderr
r = run(["calibrate", "good.csv", "-o", "geo.json", "--method", "geometric"])
assert r.returncode == 0, r.stderr
r = run(["calibrate", "good.csv", "-o", "idw.json"])
assert r.returncode == 0, r.stderr
(W / "targets.csv").write_text("x_mm,y_mm,phi_deg\n0,0,0\n10,10,0\n")
(W / "dir").mkdir()
os.mkfifo(W / "fifo")
(W / "link.csv").symlink_to(W / "targets.csv")
lines = (W / "good.csv").read_text().splitlines()


def csv_with(i, col, val, name):
    hdr = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    rows[i][hdr.index(col)] = val
    (W / name).write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    return name


cases = []


def case(name, args, expect_rc=2, setup=None):
    cases.append((name, args, expect_rc, setup))


# paths
case("calibrate input is a folder", ["calibrate", "dir", "-o", "m.json"])
case("calibrate input is a FIFO", ["calibrate", "fifo", "-o", "m.json"])
case("calibrate input missing", ["calibrate", "nope.csv", "-o", "m.json"])
case("calibrate -o equals input", ["calibrate", "good.csv", "-o", "good.csv"])
case("calibrate -o a folder", ["calibrate", "good.csv", "-o", "dir"])
case("calibrate -o empty", ["calibrate", "good.csv", "-o", ""])
case("calibrate -o /dev/full", ["calibrate", "good.csv", "-o", "/dev/full"])
case("calibrate -o FIFO", ["calibrate", "good.csv", "-o", "fifo"])
case("calibrate -o symlink", ["calibrate", "good.csv", "-o", "link.csv"])
case("calibrate -o under a file", ["calibrate", "good.csv", "-o", "good.csv/m.json"])
case("calibrate -o in /proc", ["calibrate", "good.csv", "-o", "/proc/m.json"])
case(
    "compensate -o equals targets",
    ["compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "targets.csv"],
)
case("compensate -o equals model", ["compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "idw.json"])
case("compensate model is folder", ["compensate", "--model", "dir", "--targets", "targets.csv", "-o", "c.csv"])
case("compensate targets FIFO", ["compensate", "--model", "idw.json", "--targets", "fifo", "-o", "c.csv"])
case("compensate -o /dev/full", ["compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "/dev/full"])
case("measure -o folder", ["measure", "--backend", "analytic", "--no-progress", "-o", "dir"])
case("measure -o empty", ["measure", "--backend", "analytic", "--no-progress", "-o", ""])
case("measure --seed -1", ["measure", "--seed", "-1", "-o", "x.csv"])
case("measure --robot-seed x", ["measure", "--robot-seed", "x", "-o", "x.csv"])
case("sensitivity -o a file", ["sensitivity", "-o", "good.csv", "--grid", "5"])
case("sensitivity --grid 0", ["sensitivity", "-o", "s", "--grid", "0"])
case("repeatability --cycles 1", ["repeatability", "--cycles", "1"])
case("evaluate --dense -3", ["evaluate", "--dense", "-3"])
# values
case("calibrate x=1e300", ["calibrate", csv_with(3, "x_mm", "1e300", "x300.csv"), "-o", "m.json"])
case("calibrate x=400", ["calibrate", csv_with(3, "x_mm", "400", "x400.csv"), "-o", "m.json"])
case("calibrate alpha swapped", ["calibrate", csv_with(3, "alpha1_deg", "8.27", "aswap.csv"), "-o", "m.json"])
case("calibrate m1 far", ["calibrate", csv_with(3, "m1x_mm", "500", "m1far.csv"), "-o", "m.json"])
case("calibrate m2 = m1", ["calibrate", csv_with(3, "m2x_mm", lines[4].split(",")[7], "m2m1.csv"), "-o", "m.json"])
case(
    "calibrate 10mm outlier",
    ["calibrate", csv_with(3, "m1x_mm", str(float(lines[4].split(",")[7]) + 10), "o10.csv"), "-o", "m.json"],
)
case(
    "calibrate 1mm outlier",
    ["calibrate", csv_with(3, "m1x_mm", str(float(lines[4].split(",")[7]) + 1), "o1.csv"), "-o", "m.json"],
)
(W / "t_phi.csv").write_text("x_mm,y_mm,phi_deg\n0,0,0\n1,1,1e300\n")
case("compensate phi=1e300", ["compensate", "--model", "idw.json", "--targets", "t_phi.csv", "-o", "c.csv"])
(W / "t_far.csv").write_text("x_mm,y_mm,phi_deg\n0,0,0\n1,1,0\n2,2,0\n300,0,0\n")
case("compensate unreachable row 4", ["compensate", "--model", "idw.json", "--targets", "t_far.csv", "-o", "c.csv"])
case(
    "compensate unreachable row 4 (mlp)",
    ["compensate", "--model", str(REPO / "models/residual_mlp.json"), "--targets", "t_far.csv", "-o", "c.csv"],
)
case(
    "compensate unreachable row 4 (rl)",
    ["compensate", "--model", str(REPO / "models/rl_policy.json"), "--targets", "t_far.csv", "-o", "c.csv"],
)
(W / "t_dup.csv").write_text("x_mm,y_mm,phi_deg\n-60,0,0\n-60,0,0\n")
case("compensate duplicate rows", ["compensate", "--model", "idw.json", "--targets", "t_dup.csv", "-o", "c.csv"])
(W / "t_nan.csv").write_text("x_mm,y_mm,phi_deg\n0,0,0\nnan,0,0\n")
case("compensate NaN", ["compensate", "--model", "idw.json", "--targets", "t_nan.csv", "-o", "c.csv"])
(W / "t_bin.csv").write_bytes(b"x_mm,y_mm,phi_deg\n\x00\x01\x02\n")
case("compensate binary targets", ["compensate", "--model", "idw.json", "--targets", "t_bin.csv", "-o", "c.csv"])
# model files
doc = json.loads((W / "geo.json").read_text())


def model(name, mutate, rehash=True):
    d = json.loads(json.dumps(doc))
    mutate(d)
    if rehash:
        from fourrrr.io import model_file as compensation

        d["sha256"] = compensation._digest(d)
    (W / name).write_text(json.dumps(d))
    return name


case(
    "model kind relabelled (no rehash)",
    [
        "compensate",
        "--model",
        model("k.json", lambda d: d.update(kind="residual-mlp"), False),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model errors wrong type (rehash)",
    [
        "compensate",
        "--model",
        model("t.json", lambda d: d["payload"]["geometry"].update(errors="abc")),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model errors 27 items (rehash)",
    [
        "compensate",
        "--model",
        model("t27.json", lambda d: d["payload"]["geometry"]["errors"].pop()),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model mode 7 (rehash)",
    [
        "compensate",
        "--model",
        model("m7.json", lambda d: d["payload"].update(mode=7)),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model L1 negative (rehash)",
    [
        "compensate",
        "--model",
        model("L1.json", lambda d: d["payload"]["geometry"]["robot"]["chains"][0].update(L1_mm=-5)),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
# the robot a model file records (issue 14)
case(
    "model of another robot (--robot 3rrr-120)",
    ["compensate", "--model", "geo.json", "--targets", "targets.csv", "-o", "c.csv", "--robot", "3rrr-120"],
)
case(
    "model recorded robot edited (no rehash)",
    [
        "compensate",
        "--model",
        model("re.json", lambda d: d["robot"].update(toml=d["robot"]["toml"].replace("245.0", "246.0", 1)), False),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model recorded robot not TOML (rehash)",
    [
        "compensate",
        "--model",
        model("rt.json", lambda d: d["robot"].update(toml="[[chains]\n")),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "model recorded robot missing (rehash)",
    ["compensate", "--model", model("rm.json", lambda d: d.pop("robot")), "--targets", "targets.csv", "-o", "c.csv"],
)
(W / "deep.json").write_text("[" * 100000 + "]" * 100000)
case("model deep nesting", ["compensate", "--model", "deep.json", "--targets", "targets.csv", "-o", "c.csv"])
(W / "nanm.json").write_text((W / "geo.json").read_text().replace('"mode": 1', '"mode": NaN'))
case("model NaN literal", ["compensate", "--model", "nanm.json", "--targets", "targets.csv", "-o", "c.csv"])
idoc = json.loads((W / "idw.json").read_text())


def imodel(name, mutate):
    d = json.loads(json.dumps(idoc))
    mutate(d)
    from fourrrr.io import model_file as compensation

    d["sha256"] = compensation._digest(d)
    (W / name).write_text(json.dumps(d))
    return name


case(
    "idw iterations 1e9 (rehash)",
    [
        "compensate",
        "--model",
        imodel("it.json", lambda d: d["payload"].update(iterations=10**9)),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "idw points/residuals mismatch (rehash)",
    [
        "compensate",
        "--model",
        imodel("pm.json", lambda d: d["payload"]["residuals"].pop()),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
case(
    "idw power 1e6 (rehash)",
    [
        "compensate",
        "--model",
        imodel("pw.json", lambda d: d["payload"].update(power=1e6)),
        "--targets",
        "targets.csv",
        "-o",
        "c.csv",
    ],
)
# training script
case(
    "train_residual 1 pose",
    [
        "script",
        str(REPO / "training/train_residual.py"),
        "--measurements",
        "one.csv",
        "--out",
        "r.json",
        "--no-progress",
    ],
    setup=lambda: (W / "one.csv").write_text("\n".join(lines[:2]) + "\n"),
)
case(
    "train_residual 19 poses",
    [
        "script",
        str(REPO / "training/train_residual.py"),
        "--measurements",
        "n19.csv",
        "--out",
        "r.json",
        "--no-progress",
    ],
    setup=lambda: (W / "n19.csv").write_text("\n".join(lines[:20]) + "\n"),
)
case(
    "train_residual --out equals input",
    [
        "script",
        str(REPO / "training/train_residual.py"),
        "--measurements",
        "good.csv",
        "--out",
        "good.csv",
        "--no-progress",
    ],
)
case(
    "train_residual --measurements folder",
    ["script", str(REPO / "training/train_residual.py"), "--measurements", "dir", "--out", "r.json", "--no-progress"],
)
case(
    "train_residual --out a folder",
    ["script", str(REPO / "training/train_residual.py"), "--measurements", "good.csv", "--out", "dir", "--no-progress"],
)

# --- CSV formats (class: held before, must keep holding) ---
hdr = lines[0]


def write(name, text, mode="w"):
    (W / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    return name


case(
    "csv BOM",
    ["calibrate", write("bom.csv", b"\xef\xbb\xbf" + "\n".join(lines).encode() + b"\n"), "-o", "bom.json"],
    expect_rc=0,
)
case("csv CRLF", ["calibrate", write("crlf.csv", "\r\n".join(lines) + "\r\n"), "-o", "crlf.json"], expect_rc=0)
cols = hdr.split(",")
rows = [line.split(",") for line in lines[1:]]
perm = [cols[1], cols[0]] + cols[2:]
case(
    "csv columns reordered",
    [
        "calibrate",
        write("reord.csv", "\n".join([",".join(perm)] + [",".join([r[1], r[0]] + r[2:]) for r in rows]) + "\n"),
        "-o",
        "m.json",
    ],
)
case(
    "csv column missing",
    [
        "calibrate",
        write("miss.csv", "\n".join([",".join(cols[:-1])] + [",".join(r[:-1]) for r in rows]) + "\n"),
        "-o",
        "m.json",
    ],
)
case(
    "csv comma decimals",
    [
        "calibrate",
        write("comma.csv", "\n".join([hdr] + [";".join(r) for r in rows]).replace(".", ",") + "\n"),
        "-o",
        "m.json",
    ],
)
case("csv empty file", ["calibrate", write("empty.csv", ""), "-o", "m.json"])
case("csv header only", ["calibrate", write("hdr.csv", hdr + "\n"), "-o", "m.json"])
case("csv text cell", ["calibrate", csv_with(5, "y_mm", "abc", "text.csv"), "-o", "m.json"])
case("csv 1e400 cell", ["calibrate", csv_with(5, "m2y_mm", "1e400", "inf.csv"), "-o", "m.json"])
case("csv binary", ["calibrate", write("bin.csv", bytes(range(256)) * 4), "-o", "m.json"])
case(
    "csv latin-1",
    ["calibrate", write("lat.csv", ("\n".join(lines) + "\n# caf\xe9\n").encode("latin-1")), "-o", "m.json"],
)
case("csv duplicate row", ["calibrate", write("dup.csv", "\n".join(lines + [lines[3]]) + "\n"), "-o", "m.json"])
case("csv phi 1e300", ["calibrate", csv_with(2, "phi_deg", "1e300", "phi.csv"), "-o", "m.json"])
case(
    "csv quoted newline",
    [
        "calibrate",
        write("q.csv", "\n".join(lines[:3]) + '\n"1\n2",' + lines[3].split(",", 1)[1] + "\n"),
        "-o",
        "m.json",
    ],
)
# --- report / training / env ---
case("report --robots 0", ["report", "--robots", "0", "--out", "rep"])
case("report --workers -2", ["report", "--workers", "-2", "--out", "rep"])
case("report --out a file", ["report", "--quick", "--out", "good.csv"])
case(
    "train_rl --out = base",
    [
        "script",
        str(REPO / "training/train_rl.py"),
        "--base",
        str(REPO / "models/residual_mlp.json"),
        "--out",
        str(REPO / "models/residual_mlp.json"),
        "--total-timesteps",
        "10",
    ],
)
case("train_rl --seeds -1", ["script", str(REPO / "training/train_rl.py"), "--seeds", "-1", "--out", "p.json"])
case(
    "train_rl --base folder",
    ["script", str(REPO / "training/train_rl.py"), "--base", "dir", "--out", "p.json", "--no-evaluate"],
)
case("train_rl --out not json", ["script", str(REPO / "training/train_rl.py"), "--out", "p", "--total-timesteps", "10"])
ENV = """
import warnings, numpy as np, gymnasium as gym, fourrrr
env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0)
try:
    env.step(np.array(%s, dtype=np.float64))
except Exception as exc:
    import sys; print(f"{type(exc).__name__}: {exc}", file=sys.stderr); sys.exit(2)
"""
for label, action in (
    ("NaN action", "[np.nan, 0, 0, 0]"),
    ("inf action", "[np.inf, 0, 0, 0]"),
    ("wrong-shape action", "[0, 0, 0]"),
    ("action 1e300", "[1e300, 0, 0, 0]"),
):
    case(
        f"env {label}", ["script", "-c", ENV % action], expect_rc=0 if "1e300" in action else 2
    )  # documented: clipped to [-1, 1]
case(
    "compensate rl model, unreachable row 4 (crafted geometry)",
    ["compensate", "--model", str(REPO / "models/rl_policy.json"), "--targets", "t_far.csv", "-o", "c.csv"],
)

rows = []
for name, args, expect, setup in cases:
    if setup:
        setup()
    before = snap()
    try:
        r = run(args)
        rc, err = r.returncode, r.stderr.strip()
    except subprocess.TimeoutExpired:
        rc, err = "timeout", ""
    after = snap()
    changed = sorted(set(k for k in set(before) | set(after) if before.get(k) != after.get(k)))
    changed = [c.replace(str(W) + "/", "") for c in changed]
    tb = "Traceback" in err
    errlines = [e for e in err.splitlines() if e.strip()]
    ok = rc == expect and not tb and len(errlines) <= 1 and (not changed or expect == 0)
    rows.append((ok, name, rc, len(errlines), tb, changed, errlines[-1][:200] if errlines else ""))
for ok, name, rc, n, tb, changed, last in rows:
    print(f"{'ok ' if ok else 'BAD'} | {name} | rc={rc} | lines={n} | tb={tb} | changed={changed} | {last}")
print(sum(r[0] for r in rows), "of", len(rows), "handled")
