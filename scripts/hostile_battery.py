#!/usr/bin/env python
"""Hostile-input battery against the fourrrr CLI, the training scripts and the env.

    python scripts/hostile_battery.py            # every case a subprocess, as a user runs it
    python scripts/hostile_battery.py --fast     # every case in this process (CI runs this form)
    python scripts/hostile_battery.py --group "robot files" --work /tmp/battery

A case is *handled* when its command exits with the expected code (2 for bad input) with at most
one line on stderr and no traceback, within its deadline, having created, changed or removed
nothing in the work folder (every input stays as it was; a case that is expected to succeed may
create files). The table prints each case and, at the end, the count per group; the exit status
is 1 when any case is defective. ``--fast`` runs each case in a fork of this process, which has
imported the CLI once: ``main`` (``fourrrr train-residual`` / ``train-rl`` for the training
scripts) under a per-case deadline, its stderr captured, killed with its children at the deadline.
The same verdicts at a fraction of the cost (no interpreter start and imports per case).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
DEADLINE_S = 30.0  # a case still running after this is defective (it would hang a user) [s]
TRAINING = {"train_residual.py": "train-residual", "train_rl.py": "train-rl"}


def cli_args(args: list[str]) -> list[str] | None:
    """A case's arguments as the fourrrr CLI's (a training script is its ``fourrrr train-…``); None: not the CLI."""
    if args[0] != "script":
        return args
    name = Path(args[1]).name
    return [TRAINING[name], *args[2:]] if name in TRAINING else None


def run_subprocess(args: list[str], cwd: Path, deadline: float, env_vars: dict | None = None) -> tuple[object, str]:
    env = dict(os.environ, MPLBACKEND="Agg", **(env_vars or {}))
    cmd = [PY, "-m", "fourrrr.cli", *args] if args[0] != "script" else [PY, *args[1:]]
    try:
        r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=deadline, env=env)
    except subprocess.TimeoutExpired:
        return "timeout", ""
    return r.returncode, r.stderr


def run_fast(args: list[str], cwd: Path, deadline: float, env_vars: dict | None = None) -> tuple[object, str]:
    """One case in a fork of this process (the imports are done once, here): its stdout and stderr at the
    file-descriptor level, killed with its own children at the deadline; ``env_vars`` set in the fork only."""
    from fourrrr.cli import main

    with tempfile.TemporaryFile() as err:
        pid = os.fork()
        if pid == 0:  # the case
            code = 1
            try:
                os.setpgid(0, 0)  # its own process group: a pool it starts dies with it
                os.environ.update(env_vars or {})
                os.chdir(cwd)
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 1)
                os.dup2(err.fileno(), 2)
                sys.stdout = open(1, "w", closefd=False)
                sys.stderr = open(2, "w", closefd=False)
                warnings.simplefilter("default")  # as a fresh interpreter shows them
                argv = cli_args(args)
                try:
                    if argv is None:  # a Python snippet (the env cases)
                        exec(compile(args[2], "<case>", "exec"), {"__name__": "__main__"})
                        code = 0
                    else:
                        code = int(main(argv))
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                except BaseException:
                    import traceback

                    traceback.print_exc()
                    code = 1
            finally:
                with contextlib.suppress(Exception):
                    sys.stdout.flush()
                    sys.stderr.flush()
                os._exit(code)
        end = time.monotonic() + deadline
        rc: object = "timeout"
        while time.monotonic() < end:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                rc = os.waitstatus_to_exitcode(status)
                break
            time.sleep(0.005)
        else:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        with contextlib.suppress(ProcessLookupError):  # what the case started and left running
            os.killpg(pid, signal.SIGKILL)
        err.seek(0)
        return rc, err.read().decode("utf-8", "replace")


def snap(w: Path) -> dict:
    out = {}
    for p in w.rglob("*"):
        if p.is_symlink():
            out[str(p)] = ("link", os.readlink(p))
        elif p.is_fifo():
            out[str(p)] = "fifo"
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            out[str(p)] = "dir"
    return out


class Battery:
    def __init__(self, w: Path, fast: bool):
        self.w, self.fast = w, fast
        self.cases: list[tuple[str, str, list[str], int, object, dict[str, str]]] = []
        self.current = "misc"

    def group(self, name: str) -> None:
        self.current = name

    def case(self, name, args, expect_rc=2, setup=None, env=None) -> None:
        """``env``: environment variables the case's command runs with (the rest as this process's)."""
        self.cases.append((self.current, name, [str(a) for a in args], expect_rc, setup, dict(env or {})))

    def run(self, args: list[str], deadline: float = DEADLINE_S, env: dict | None = None) -> tuple[object, str]:
        return (run_fast if self.fast else run_subprocess)(args, self.w, deadline, env)

    def fixture(self, args: list[str]) -> None:
        rc, err = self.run(args, 600.0)
        if rc != 0:
            raise SystemExit(f"fixture {args} failed ({rc}): {err[-2000:]}")

    def write(self, name: str, text: str | bytes) -> str:
        (self.w / name).write_bytes(text if isinstance(text, bytes) else text.encode())
        return name


def classic(b: Battery) -> None:
    """The cases of the earlier rounds (paths, values, model files, CSV formats, the training scripts):
    they must keep holding. Their fixtures: a campaign, two models, a targets file, a folder, a FIFO, a link."""
    W, case, group, fixture = b.w, b.case, b.group, b.fixture
    fixture(["measure", "--backend", "analytic", "--no-progress", "-o", "good.csv"])

    fixture(["calibrate", "good.csv", "-o", "geo.json", "--method", "geometric"])

    fixture(["calibrate", "good.csv", "-o", "idw.json"])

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

    group("paths")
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
    case(
        "compensate -o equals model",
        ["compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "idw.json"],
    )
    case("compensate model is folder", ["compensate", "--model", "dir", "--targets", "targets.csv", "-o", "c.csv"])
    case("compensate targets FIFO", ["compensate", "--model", "idw.json", "--targets", "fifo", "-o", "c.csv"])
    case(
        "compensate -o /dev/full", ["compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "/dev/full"]
    )
    case("measure -o folder", ["measure", "--backend", "analytic", "--no-progress", "-o", "dir"])
    case("measure -o empty", ["measure", "--backend", "analytic", "--no-progress", "-o", ""])
    case("measure --seed -1", ["measure", "--seed", "-1", "-o", "x.csv"])
    case("measure --robot-seed x", ["measure", "--robot-seed", "x", "-o", "x.csv"])
    case("measure --preset backlash (renamed: paper)", ["measure", "--preset", "backlash", "-o", "x.csv"])
    case("report --preset backlash (renamed: paper)", ["report", "--preset", "backlash", "--quick", "-o", "r"])
    case("sensitivity -o a file", ["sensitivity", "-o", "good.csv", "--grid", "5"])
    case("sensitivity --grid 0", ["sensitivity", "-o", "s", "--grid", "0"])
    case("repeatability --cycles 1", ["repeatability", "--cycles", "1"])
    case("evaluate --dense -3", ["evaluate", "--dense", "-3"])
    group("values")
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
    group("model files")
    doc = json.loads((W / "geo.json").read_text())

    def model(name, mutate, rehash=True, source=None):
        """A copy of the geometric model (or of ``source``) changed by ``mutate``, re-signed unless not ``rehash``."""
        d = json.loads(json.dumps(doc if source is None else source))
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
    group("model files")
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
        [
            "compensate",
            "--model",
            model("rm.json", lambda d: d.pop("robot")),
            "--targets",
            "targets.csv",
            "-o",
            "c.csv",
        ],
    )
    (W / "deep.json").write_text("[" * 100000 + "]" * 100000)
    case("model deep nesting", ["compensate", "--model", "deep.json", "--targets", "targets.csv", "-o", "c.csv"])
    (W / "nanm.json").write_text((W / "geo.json").read_text().replace('"mode": 1', '"mode": NaN'))
    case("model NaN literal", ["compensate", "--model", "nanm.json", "--targets", "targets.csv", "-o", "c.csv"])
    idoc = json.loads((W / "idw.json").read_text())

    def imodel(name, mutate):
        return model(name, mutate, source=idoc)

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
    group("training script")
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
        [
            "script",
            str(REPO / "training/train_residual.py"),
            "--measurements",
            "dir",
            "--out",
            "r.json",
            "--no-progress",
        ],
    )
    case(
        "train_residual --out a folder",
        [
            "script",
            str(REPO / "training/train_residual.py"),
            "--measurements",
            "good.csv",
            "--out",
            "dir",
            "--no-progress",
        ],
    )

    group("CSV formats")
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
    group("report, training, env")
    case("report --robots 0", ["report", "--robots", "0", "--out", "rep"])
    case("report --workers -2", ["report", "--workers", "-2", "--out", "rep"])
    for value in ("0", "two", "1025", " -3 "):  # the pools' default where no --workers is given
        case(
            f"report, FOURRRR_WORKERS={value!r}", ["report", "--quick", "--out", "rep"], env={"FOURRRR_WORKERS": value}
        )
    case(
        "train_rl seeds, FOURRRR_WORKERS='-1'",
        ["script", "training/train_rl.py", "--seeds", "0", "1", "--total-timesteps", "200", "--out", "p.json"],
        env={"FOURRRR_WORKERS": "-1"},
    )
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
    case(
        "train_rl --out not json",
        ["script", str(REPO / "training/train_rl.py"), "--out", "p", "--total-timesteps", "10"],
    )
    ENV = textwrap.dedent("""
    import warnings, numpy as np, gymnasium as gym, fourrrr
    env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0)
    try:
        env.step(np.array(%s, dtype=np.float64))
    except Exception as exc:
        import sys; print(f"{type(exc).__name__}: {exc}", file=sys.stderr); sys.exit(2)
    """)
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


BAD_NUMBERS = ("-1", "nan", "inf", "1e400", "x", "1_0", "\uff11\uff10", "\u0661\u0660", "9" * 40, "", "0x10")


def new_surfaces(b: Battery) -> None:
    """The surfaces of issue 28: robot and instrument files, CSV numbers, addresses, bounded reads,
    training and CLI options, policy and base, env options."""
    case, group, w = b.case, b.group, b.w
    robot = (REPO / "src/fourrrr/model/robot_files/paper-4rrr.toml").read_text()
    instrument = (REPO / "src/fourrrr/measure/instrument_files/tracker-2smr.toml").read_text()
    b.write("robot.toml", robot)
    b.write("instrument.toml", instrument)
    measure = ["measure", "--backend", "analytic", "--no-progress", "-o", "out.csv"]

    group("an input is not an output (class 1)")
    for cmd in (
        ["measure", "--backend", "analytic", "--no-progress"],
        ["sensitivity", "--grid", "5"],
        ["calibrate", "good.csv"],
        ["compensate", "--model", "idw.json", "--targets", "targets.csv"],
    ):
        for opt, f in (("--robot", "robot.toml"), ("--instrument", "instrument.toml")):
            if cmd[0] in ("sensitivity", "compensate") and opt == "--instrument":
                continue
            case(f"{cmd[0]} {opt} F -o F", [*cmd, opt, f, "-o", f])
    case(
        "train-residual --robot F --out F",
        ["script", "training/train_residual.py", "--robot", "robot.toml", "--out", "robot.toml"],
    )
    case(
        "train-rl --robot F --out F", ["script", "training/train_rl.py", "--robot", "robot.toml", "--out", "robot.toml"]
    )

    group("robot files (classes 2, 3)")
    numeric = ("platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm", "mode")
    values = (
        "1" + "0" * 5000,
        "1" + "0" * 400,
        "1e400",
        "nan",
        "inf",
        "-1",
        '"abc"',
        "true",
        "[1.0, 2.0]",
        "{ a = 1 }",
    )
    for key in numeric:
        for v in values + (("1.0", "0") if key == "mode" else ()):
            text = robot.replace(f"\n{key} = ", f"\n{key} = {v}\n_old_{key} = ", 1)
            case(f"robot {key} = {v[:12]}", [*measure, "--robot", b.write(f"r-{key}-{len(v)}-{v[:3]}.toml", text)])
    for v in ('"/../../../../tmp/ESCAPED"', "5", '""', '["a"]', '"' + "n" * 5000 + '"'):
        text = robot.replace('name = "paper-4rrr"', f"name = {v}", 1)
        case(
            f"robot name = {v[:20]}",
            [*measure, "--robot", b.write(f"r-name-{len(v)}.toml", text)],
            expect_rc=2 if not v.startswith('"/') else 0,
        )
    case("robot file is not TOML", [*measure, "--robot", b.write("r-bad.toml", "[[chains]\n")])
    case("robot file is binary", [*measure, "--robot", b.write("r-bin.toml", bytes(range(256)))])
    case(
        "robot file with one chain",
        [*measure, "--robot", b.write("r-one.toml", robot[: robot.index("[[chains]]", robot.index("[[chains]]") + 1)])],
    )
    for cmd in (
        ["calibrate", "good.csv", "-o", "m2.json"],
        ["sensitivity", "--grid", "5", "-o", "s"],
        ["evaluate", "--dense", "5"],
        ["script", "training/train_residual.py", "--out", "r.json"],
        ["script", "training/train_rl.py", "--out", "p.json"],
    ):
        case(f"{cmd[0] if cmd[0] != 'script' else cmd[1]} --robot (L1 = nan)", [*cmd, "--robot", "r-L1_mm-3-nan.toml"])

    group("instrument files (class 3)")
    for key, line in (
        ("sigma_mm", "sigma_mm = [0.0012, 0.0012]"),
        ("uv_mm", "uv_mm = [100.0, 0.0]"),
        ("frame", 'frame = "instrument"'),
    ):
        for v in (
            "[" + "1" + "0" * 5000 + ", 1.0]",
            "[nan, 1.0]",
            "[inf, 0.0]",
            "[-1.0, 1.0]",
            '"abc"',
            "[1.0]",
            "true",
            "1e400",
        ):
            case(
                f"instrument {key} = {v[:12]}",
                [
                    *measure,
                    "--instrument",
                    b.write(f"i-{key}-{len(v)}-{v[:3]}.toml", instrument.replace(line, f"{key} = {v}", 1)),
                ],
                expect_rc=0 if (key, v) == ("uv_mm", "[-1.0, 1.0]") else 2,  # a mount left of the centre is one
            )
    case(
        "instrument without points",
        [*measure, "--instrument", b.write("i-nopts.toml", instrument[: instrument.index("[[points]]")])],
    )
    case("instrument not TOML", [*measure, "--instrument", b.write("i-bad.toml", "sigma_mm = [\n")])
    case("instrument unknown key", [*measure, "--instrument", b.write("i-key.toml", instrument + "\nextra = 1\n")])

    group("CSV numbers (class 3)")
    lines = (w / "good.csv").read_text().splitlines()
    for label, cell in (
        ("1_0", "1_0"),
        ("full-width 10", "\uff11\uff10"),
        ("Arabic-Indic 10", "\u0661\u0660"),
        ("-60.03_9", "-60.03_9"),
        ("0x10", "0x10"),
        ("1e", "1e"),
        (".", "."),
        ("+-1", "+-1"),
        ("infinity", "infinity"),
        ("-nan", "-nan"),
        ("1e300", "1e300"),
        ("  ", "  "),
        ("1,5", '"1,5"'),
        ("1e-400", "1e-400x"),
    ):
        for col in ("x_mm", "alpha1_deg", "m1x_mm"):
            hdr = lines[0].split(",")
            rows = [ln.split(",") for ln in lines[1:]]
            rows[4][hdr.index(col)] = cell
            name = b.write(
                f"n-{col}-{abs(hash(label)) % 10**8}.csv", "\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n"
            )
            case(f"csv {col} = {label}", ["calibrate", name, "-o", "m.json"])
    case(
        "csv header x_mm with a trailing space",
        [
            "calibrate",
            b.write("h-space.csv", "\n".join([lines[0].replace("x_mm", "x_mm ", 1), *lines[1:]]) + "\n"),
            "-o",
            "m.json",
        ],
    )
    case(
        "csv alpha1_deg = 1e300 on every row",
        [
            "calibrate",
            b.write(
                "a300.csv",
                "\n".join(
                    [lines[0]]
                    + [
                        ln.split(",", 4)[0]
                        + ","
                        + ",".join(ln.split(",")[1:3])
                        + ",1e300,"
                        + ",".join(ln.split(",")[4:])
                        for ln in lines[1:]
                    ]
                )
                + "\n",
            ),
            "-o",
            "m.json",
        ],
    )

    group("addresses (class 4)")
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    threading.Thread(
        target=lambda: [silent.accept() for _ in range(100)], daemon=True
    ).start()  # accepts, never answers
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    closed_port = closed.getsockname()[1]
    closed.close()
    report = ["report", "--quick", "--robots", "1", "--engine", "dask", "--out", "rep", "--address"]
    for addr in (
        f"tcp://127.0.0.1:{silent.getsockname()[1]}",
        f"tcp://127.0.0.1:{closed_port}",
        "tcp://256.1.1.1:1",
        "http://127.0.0.1:1",
        "tls://127.0.0.1:1",
        "inproc://x",
        "ucx://127.0.0.1:1",
        "tcp://",
        "tcp://127.0.0.1",
        "tcp://127.0.0.1:0",
        "tcp://127.0.0.1:99999",
        "tcp://127.0.0.1:x",
        "127.0.0.1:1",
        "",
        "tcp://[::1",
        "tcp://a b:1",
        "ws://127.0.0.1:1",
    ):
        case(f"report --address {addr[:40]}", [*report, addr])
    case(
        "report --address without --engine dask",
        ["report", "--quick", "--out", "rep", "--address", "tcp://127.0.0.1:1"],
    )

    group("bounded reads (class 6)")
    for label, path in (("/dev/zero", "/dev/zero"), ("a FIFO", "fifo"), ("a folder", "dir")):
        case(f"--robot {label}", [*measure, "--robot", path])
        case(f"--instrument {label}", [*measure, "--instrument", path])
        case(f"calibrate {label}", ["calibrate", path, "-o", "m.json"])
        case(f"compensate --model {label}", ["compensate", "--model", path, "--targets", "targets.csv", "-o", "c.csv"])
        case(f"compensate --targets {label}", ["compensate", "--model", "idw.json", "--targets", path, "-o", "c.csv"])
        case(
            f"train-residual --measurements {label}",
            ["script", "training/train_residual.py", "--measurements", path, "--out", "r.json"],
        )
        case(f"train-rl --base {label}", ["script", "training/train_rl.py", "--base", path, "--out", "p.json"])
        if path != "dir":  # a folder is what --models-dir asks for
            case(
                f"report --models-dir {label}",
                ["report", "--quick", "--robots", "1", "--out", "rep", "--models-dir", path],
            )
    (w / "zero.json").symlink_to("/dev/zero")
    case(
        "compensate --model a symlink to /dev/zero",
        ["compensate", "--model", "zero.json", "--targets", "targets.csv", "-o", "c.csv"],
    )
    case(
        "report --models-dir a file", ["report", "--quick", "--robots", "1", "--out", "rep", "--models-dir", "good.csv"]
    )

    group("policy and base (class 7)")
    case(
        "train-rl --base an RL policy",
        ["script", "training/train_rl.py", "--base", str(REPO / "models/rl_policy.json"), "--out", "p.json"],
    )
    case("train-rl --base a CSV", ["script", "training/train_rl.py", "--base", "good.csv", "--out", "p.json"])
    case(
        "train-rl --base a geometric model",
        ["script", "training/train_rl.py", "--base", "geo.json", "--out", "p.json", "--total-timesteps", "x"],
    )

    group("training options (class 5)")
    for script, options in (
        (
            "training/train_residual.py",
            (
                "--epochs",
                "--ensemble",
                "--hidden",
                "--harmonics",
                "--lr",
                "--weight-decay",
                "--robot-seed",
                "--seed",
                "--budget",
                "--setup-seed",
                "--curve-budgets",
                "--curve-seeds",
            ),
        ),
        (
            "training/train_rl.py",
            (
                "--total-timesteps",
                "--robot-seed",
                "--action-scale-rad",
                "--reward-scale-mm",
                "--episode-length",
                "--workspace-half-width-mm",
                "--gamma",
                "--learning-rate",
                "--batch-size",
                "--net-arch",
                "--learning-starts",
                "--train-freq",
                "--ent-coef",
                "--action-noise-std",
                "--gradient-steps",
                "--hindsight-copies",
                "--hindsight-sigma-um",
                "--threads",
                "--setup-seed",
                "--seeds",
                "--approaches",
                "--workers",
            ),
        ),
    ):
        for opt in options:
            for v in BAD_NUMBERS:
                case(f"{Path(script).stem} {opt} {v[:10]!r}", ["script", script, opt, v, "--out", "t.json"])
    case(
        "train-residual --hidden 0 --no-select: nothing written",
        ["script", "training/train_residual.py", "--hidden", "0", "--no-select", "--out", "o.json"],
    )

    group("CLI numeric options")
    for cmd, opt in (
        (measure, "--seed"),
        (measure, "--robot-seed"),
        (measure, "--setup-seed"),
        (["repeatability"], "--cycles"),
        (["sensitivity", "-o", "s"], "--grid"),
        (["evaluate"], "--dense"),
        (["report", "--quick", "--out", "rep"], "--robots"),
        (["report", "--quick", "--out", "rep"], "--workers"),
        (["report", "--quick", "--out", "rep"], "--rl-steps"),
        (["report", "--quick", "--out", "rep"], "--setup-seed"),
    ):
        for v in BAD_NUMBERS:
            case(f"{cmd[0]} {opt} {v[:10]!r}", [*cmd, opt, v])
    case("measure --placement nan,0,0", [*measure, "--instrument", "tracker-2smr", "--placement", "nan,0,0"])
    case("measure --placement 1,2", [*measure, "--instrument", "tracker-2smr", "--placement", "1,2"])
    case("measure --placement 1e400,0,0", [*measure, "--instrument", "tracker-2smr", "--placement", "1e400,0,0"])

    group("env options (class 9)")
    snippet = """
import sys, warnings, numpy as np, gymnasium as gym, fourrrr
from fourrrr.errors import InputError
warnings.simplefilter("error")
try:
    {body}
except (InputError, gym.error.Error) as exc:
    print(f"{{type(exc).__name__}}: {{exc}}", file=sys.stderr); sys.exit(2)
"""
    make = 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0)'
    bodies = {
        "episode_length nan": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"episode_length": float("nan")})',
        "episode_length -1": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"episode_length": -1})',
        "episode_length 1e300": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"episode_length": 1e300})',
        "episode_length 'x'": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"episode_length": "x"})',
        "episode_length True": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"episode_length": True})',
        "unknown reset option": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options={"nope": 1})',
        "reset options not a dict": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=0, options=[1])',
        "complex action": make + "; env.step(np.array([1j, 0, 0, 0]))",
        "NaN action": make + "; env.step(np.array([np.nan, 0, 0, 0]))",
        "inf action": make + "; env.step(np.array([np.inf, 0, 0, 0]))",
        "wrong-shape action": make + "; env.step(np.zeros(3))",
        "string action": make + '; env.step(np.array(["a", "b", "c", "d"]))',
        "object action": make + "; env.step(np.array([None, 0, 0, 0], dtype=object))",
        "backend 'x'": 'gym.make("FourRRR-v0", backend="x")',
        "preset 'x'": 'gym.make("FourRRR-v0", preset="x")',
        "reward_shape 'x'": 'gym.make("FourRRR-v0", reward_shape="x")',
        "episode_length nan at make": 'gym.make("FourRRR-v0", episode_length=float("nan"))',
        "action_scale_rad -1": 'gym.make("FourRRR-v0", action_scale_rad=-1.0)',
        "seed -1": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed=-1)',
        "seed 'x'": 'env = gym.make("FourRRR-v0", backend="analytic"); env.reset(seed="x")',
    }
    for label, body in bodies.items():
        case(f"env {label}", ["script", "-c", snippet.format(body=body)])

    group("vector env and tasks (issue 26)")
    vec = 'v = gym.make_vec("FourRRR-v0", num_envs=4, backend="analytic")'
    ready = vec + "; v.reset(seed=0)"
    bodies = {
        "num_envs 0": 'gym.make_vec("FourRRR-v0", num_envs=0, vectorization_mode="vector_entry_point")',
        "num_envs -3": 'gym.make_vec("FourRRR-v0", num_envs=-3, vectorization_mode="vector_entry_point")',
        "num_envs 2.5": 'gym.make_vec("FourRRR-v0", num_envs=2.5, vectorization_mode="vector_entry_point")',
        "num_envs True": 'gym.make_vec("FourRRR-v0", num_envs=True, vectorization_mode="vector_entry_point")',
        "num_envs 10**9": 'gym.make_vec("FourRRR-v0", num_envs=10**9, vectorization_mode="vector_entry_point")',
        "autoreset_mode 'x'": 'gym.make_vec("FourRRR-v0", num_envs=2, autoreset_mode="x")',
        "render_mode rgb_array": 'gym.make_vec("FourRRR-v0", num_envs=2, render_mode="rgb_array")',
        "max_episode_steps 0": 'gym.make_vec("FourRRR-v0", num_envs=2, max_episode_steps=0)',
        "max_episode_steps 'x'": 'gym.make_vec("FourRRR-v0", num_envs=2, max_episode_steps="x")',
        "unknown option": 'gym.make_vec("FourRRR-v0", num_envs=2, episode_lenght=3)',
        "step before reset": vec + "; v.step(np.zeros((4, 4)))",
        "NaN actions": ready + "; a = np.zeros((4, 4)); a[2, 1] = np.nan; v.step(a)",
        "inf actions": ready + "; v.step(np.full((4, 4), np.inf))",
        "complex actions": ready + "; v.step(np.zeros((4, 4), complex))",
        "actions of one env": ready + "; v.step(np.zeros(4))",
        "actions (4, 5)": ready + "; v.step(np.zeros((4, 5)))",
        "string actions": ready + '; v.step([["a"] * 4] * 4)',
        "object actions": ready + "; v.step(np.full((4, 4), None, dtype=object))",
        "seed list too short": vec + "; v.reset(seed=[1, 2])",
        "seed -1": vec + "; v.reset(seed=-1)",
        "seed 'x'": vec + '; v.reset(seed="x")',
        "reset_mask before reset": vec + '; v.reset(options={"reset_mask": np.ones(4, bool)})',
        "reset_mask all False": ready + '; v.reset(options={"reset_mask": np.zeros(4, bool)})',
        "reset_mask of ints": ready + '; v.reset(options={"reset_mask": np.ones(4, int)})',
        "reset_mask wrong shape": ready + '; v.reset(options={"reset_mask": np.ones(3, bool)})',
        "reset_mask a list": ready + '; v.reset(options={"reset_mask": [True] * 4})',
        "unknown reset option": ready + '; v.reset(options={"episode_length": 3})',
        "unreachable batched move": (
            'v = gym.make_vec("FourRRR-v0", num_envs=4, backend="analytic", action_scale_rad=1.0); '
            "v.reset(seed=0); v.step(-np.ones((4, 4)))"
        ),
        "workers 0": 'gym.make_vec("FourRRR-v0", num_envs=4, workers=0)',
        "workers 2.5": 'gym.make_vec("FourRRR-v0", num_envs=4, workers=2.5)',
        "workers 'x'": 'gym.make_vec("FourRRR-v0", num_envs=4, workers="x")',
        "workers > num_envs": 'gym.make_vec("FourRRR-v0", num_envs=2, workers=3)',
        "context 'x'": 'gym.make_vec("FourRRR-v0", num_envs=4, workers=2, context="x")',
        "sharded, NaN actions": (
            'v = gym.make_vec("FourRRR-v0", num_envs=4, backend="analytic", workers=2); v.reset(seed=0); '
            "a = np.zeros((4, 4)); a[3, 0] = np.nan; v.step(a)"
        ),
        "sharded, unreachable move": (
            'v = gym.make_vec("FourRRR-v0", num_envs=4, backend="analytic", workers=2, action_scale_rad=1.0); '
            "v.reset(seed=0); v.step(-np.ones((4, 4)))"
        ),
        "sharded, step after close": (
            'v = gym.make_vec("FourRRR-v0", num_envs=4, backend="analytic", workers=2); v.reset(seed=0); '
            "v.close(); v.step(np.zeros((4, 4)))"
        ),
        "backlash task, unknown preset": 'gym.make("FourRRR-Backlash-v0", preset="x")',
        "FourRRR-v0, the renamed preset": 'gym.make("FourRRR-v0", preset="backlash")',
        "3RRR task, 4 actions": 'e = gym.make("ThreeRRR-v0", backend="analytic"); e.reset(seed=0); e.step(np.zeros(4))',
    }
    # the vector env's documented errors: InputError, gymnasium's (ResetNeeded; ClosedEnvironmentError, as
    # AsyncVectorEnv's, for a sharded env stepped after close), TypeError for an unknown keyword (as
    # gym.make's), a robot's MoveError naming it
    vector_snippet = snippet.replace(
        "except (InputError, gym.error.Error)",
        "except (InputError, gym.error.Error, gym.error.ClosedEnvironmentError, TypeError, MoveError)",
    )
    vector_snippet = vector_snippet.replace(
        "from fourrrr.errors import InputError", "from fourrrr.errors import InputError, MoveError"
    )
    for label, body in bodies.items():
        case(f"vector {label}", ["script", "-c", vector_snippet.format(body=body)])

    group("drift task and reference results (issue 26)")
    drift = 'e = gym.make("FourRRR-Drift-v0", backend="analytic"); e.reset(seed=0)'
    bodies = {
        "drift 'hot'": 'gym.make("FourRRR-v0", drift="hot")',
        "drift None": 'gym.make("FourRRR-v0", drift=None)',
        "drift with a given cell": (
            "from fourrrr.measure import simulated_cell; "
            'gym.make("FourRRR-v0", drift="thermal", cell=simulated_cell("paper", "analytic"))'
        ),
        "observe_error 'yes'": 'gym.make("FourRRR-v0", observe_error="yes")',
        "observe_error 1": 'gym.make("FourRRR-v0", observe_error=1)',
        "drift task, NaN action": drift + "; e.step(np.array([np.nan, 0, 0, 0]))",
        "drift task, reset option": drift + '; e.reset(options={"drift": "none"})',
        "feedback policy commanded open loop": (
            "from fourrrr.rl.policy import RLCompensator; "
            'p = RLCompensator(None, None, 3e-4, {"env_options": {"observe_error": True}}); p.command(np.zeros((2, 3)))'
        ),
        "feedback policy, NaN reading": (
            "from fourrrr.rl.policy import RLCompensator; "
            'p = RLCompensator(None, None, 3e-4, {"env_options": {"observe_error": True}}); '
            "p.command_next(np.zeros(3), np.zeros(3), [np.nan, 0, 0])"
        ),
        "feedback fit without the reading": (
            "from fourrrr.rl.supervised import fit_error_model; from fourrrr.model.description import DEFAULT_ROBOT; "
            'fit_error_model(np.zeros((10, 10)), np.zeros((10, 3)), "feedback", 0, DEFAULT_ROBOT)'
        ),
        "tracking compensator, NaN reading": (
            "from fourrrr.rl.geometric import GeometricCompensator, GeometricFit; "
            "from fourrrr.model.description import DEFAULT_ROBOT; "
            "f = GeometricFit(DEFAULT_ROBOT, np.zeros(28), np.zeros((28, 28)), np.ones(3), 0.0, 0.0, 1.0, False); "
            'GeometricCompensator(None, f, "tracking").command_next(np.zeros(3), np.zeros(3), [np.nan, 0, 0])'
        ),
        "geometric fit of 3 moves": (
            "from fourrrr.rl.geometric import fit_geometric; from fourrrr.rl.supervised import Moves; "
            "from fourrrr.model.description import DEFAULT_ROBOT; z = np.zeros((3, 3)); "
            'fit_geometric(Moves(np.zeros((3, 10)), z, z, z, np.zeros(3, int), 3), DEFAULT_ROBOT, "static")'
        ),
        "supervised fit of 3 rows": (
            "from fourrrr.rl.supervised import fit_error_model; from fourrrr.model.description import DEFAULT_ROBOT; "
            'fit_error_model(np.zeros((3, 10)), np.zeros((3, 3)), "static", 0, DEFAULT_ROBOT)'
        ),
    }
    for label, body in bodies.items():
        case(f"drift {label}", ["script", "-c", vector_snippet.format(body=body)])
    module = """
import sys
from fourrrr.rl.{module} import main
raise SystemExit(main({argv!r}))
"""
    w.joinpath("not-json.json").write_text("{ nope")
    w.joinpath("short.json").write_text('{"seeds": [0]}')
    row = {"task": "FourRRR-v0", "method": "supervised, static", "seed": 0, "measurements": 100, "score": 1.0,
           "um": 5.0, "base_um": 6.0, "floor_um": 5.0}  # fmt: skip
    figures = {"tasks": [{"env_id": "FourRRR-v0", "preset": "paper-no-backlash", "robot": "paper-4rrr"}], "rows": [row],
               "methods": ["supervised, static"], "seeds": [0], "budgets": [100], "backend": "analytic"}  # fmt: skip
    w.joinpath("figures.json").write_text(json.dumps(figures))
    other = {**figures, "tasks": [{"env_id": "ThreeRRR-v0", "preset": "paper-no-backlash", "robot": "3rrr-120"}],
             "rows": [{**row, "task": "ThreeRRR-v0"}]}  # fmt: skip
    w.joinpath("data").mkdir()
    w.joinpath("data", "benchmark.json").write_text(json.dumps(other))  # where --out . would write the merge
    reference = {
        "unknown task": ["--out", "ref", "--tasks", "CartPole-v1"],
        "unknown method": ["--out", "ref", "--methods", "DQN"],
        "feedback method, no drift task": [
            "--out",
            "ref",
            "--tasks",
            "FourRRR-v0",
            "--methods",
            "geometric, tracking (ours)",
        ],
        "budget 10": ["--out", "ref", "--budgets", "10"],
        "budget 1e9": ["--out", "ref", "--budgets", "1000000000"],
        "budget x": ["--out", "ref", "--budgets", "x"],
        "seed -1": ["--out", "ref", "--seeds", "-1"],
        "workers 0": ["--out", "ref", "--workers", "0"],
        "out a FIFO": ["--out", "fifo", "--from-json", "figures.json"],
        "out inside the package": ["--out", str(REPO / "src/fourrrr"), "--from-json", "figures.json"],
        "out the figures file itself": ["--out", ".", "--from-json", "figures.json", "data/benchmark.json"],
        "from-json not JSON": ["--out", "ref", "--from-json", "not-json.json"],
        "from-json missing keys": ["--out", "ref", "--from-json", "short.json"],
        "from-json missing file": ["--out", "ref", "--from-json", "nowhere.json"],
    }
    for label, argv in reference.items():
        case(f"reference {label}", ["script", "-c", module.format(module="reference", argv=argv)])
    benchmark = {
        "env not a fourrrr id": ["--policy", str(REPO / "models/rl_policy.json"), "--env", "CartPole-v1"],
        "env of another task": ["--policy", str(REPO / "models/rl_policy.json"), "--env", "FourRRR-Drift-v0"],
    }
    for label, argv in benchmark.items():
        case(f"benchmark {label}", ["script", "-c", module.format(module="benchmark", argv=argv)])

    group("approach and backlash (issue 27)")
    b.fixture(["measure", "--backend", "analytic", "--preset", "paper", "--plan", "direction-varied",
               "--no-progress", "-o", "dv.csv"])  # fmt: skip
    dv = (w / "dv.csv").read_text().splitlines()
    case("calibrate a campaign with approach columns", ["calibrate", "dv.csv", "-o", "dv.json"], expect_rc=0)

    def dv_file(name: str, header: str | None = None, cell: tuple[int, int, str] | None = None) -> str:
        rows = [r.split(",") for r in dv]
        if header is not None:
            rows[0] = header.split(",")
        if cell is not None:
            rows[cell[0]][cell[1]] = cell[2]
        return b.write(name, "\n".join(",".join(r) for r in rows) + "\n")

    head = dv[0].split(",")
    three = ",".join(head[:-1])
    swapped = ",".join(head[:7] + head[11:] + head[7:11])
    for label, kwargs in {
        "three approach columns of four": {"header": three},
        "approach columns before the points": {"header": swapped},
        "approach angle NaN": {"cell": (2, 12, "nan")},
        "approach angle 1e9": {"cell": (2, 12, "1e9")},
        "approach angle text": {"cell": (2, 12, "left")},
        "approach angle empty": {"cell": (2, 12, "")},
    }.items():
        name = dv_file(label.replace(" ", "_") + ".csv", **kwargs)
        case(f"csv {label}", ["calibrate", name, "-o", "m.json"])
    case("direction-varied plan without returning home",
         ["measure", "--backend", "analytic", "--plan", "direction-varied", "--no-return-home", "--no-progress",
          "-o", "nr.csv"])  # fmt: skip
    case("compensate --approach sideways",
         ["compensate", "--model", str(REPO / "models/residual_mlp.json"), "--targets", "dv.csv", "-o", "c.csv",
          "--approach", "sideways"])  # fmt: skip
    shipped = json.loads((REPO / "models/residual_mlp.json").read_text())
    shipped["payload"]["features"]["direction_column"] = "anything"
    from fourrrr.io.model_file import _digest  # re-sealed, so that the loader's own check is what refuses it

    shipped["sha256"] = _digest(shipped, shipped["format_version"])
    b.write("bad-direction.json", json.dumps(shipped))
    for f in (REPO / "models").glob("residual_mlp-*.pt"):
        shutil.copy(f, w / f.name.replace("residual_mlp", "bad-direction"))
    case("model file with a foreign direction column",
         ["compensate", "--model", "bad-direction.json", "--targets", "targets.csv", "-o", "c.csv"])  # fmt: skip
    api = {
        "approach_cmd of 3 columns": (
            "from fourrrr.measure import Measurements; "
            "Measurements(np.zeros((2, 3)), np.zeros((2, 4)), np.zeros((2, 2)), np.ones((2, 2)), approach_cmd=np.zeros((2, 3)))"
        ),
        "approach_cmd of 1 row": (
            "from fourrrr.measure import Measurements; "
            "Measurements(np.zeros((2, 3)), np.zeros((2, 4)), np.zeros((2, 2)), np.ones((2, 2)), approach_cmd=np.zeros((1, 4)))"
        ),
        "approach_from of 2 rows for 48": (
            "from fourrrr.measure import LaserTracker, plan, run_campaign; from fourrrr.robots import make_robot; "
            'run_campaign(make_robot(backend="analytic"), LaserTracker(), plan("paper48"), approach_from=np.zeros((2, 3)), progress=False)'
        ),
        "directed basis without directions": (
            "from fourrrr.model.joint_basis import DirectedFeatures, PeriodicFeatures; "
            "DirectedFeatures(PeriodicFeatures.of_count(24, 2))(np.zeros((2, 4)))"
        ),
    }
    for label, body in api.items():
        case(f"approach {label}", ["script", "-c", snippet.format(body=body)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="run every case in this process (CI's form)")
    ap.add_argument("--work", help="the work folder (emptied first; default: a new temporary one)")
    ap.add_argument("--group", action="append", help="only the cases of this group (repeatable; a prefix will do)")
    ap.add_argument("--json", help="also write every case's verdict here")
    ap.add_argument("--quiet", action="store_true", help="print only the defective cases and the summary")
    args = ap.parse_args(argv)
    w = Path(args.work or tempfile.mkdtemp(prefix="fourrrr-battery-")).resolve()
    shutil.rmtree(w, ignore_errors=True)
    w.mkdir(parents=True)
    (w / "training").symlink_to(REPO / "training")  # the cases name the scripts as a user in the repository does
    b = Battery(w, args.fast)
    if args.fast:  # imported once, here: every case's fork starts with them
        import gymnasium  # noqa: F401
        import torch  # noqa: F401

        import fourrrr.cli  # noqa: F401
        import fourrrr.rl.train_cli  # noqa: F401
        import fourrrr.studies.train_residual  # noqa: F401
    classic(b)
    new_surfaces(b)
    cases = [c for c in b.cases if not args.group or any(c[0].startswith(g) for g in args.group)]
    rows = []
    t0 = time.perf_counter()
    for grp, name, cargs, expect, setup, env in cases:
        if setup:
            setup()
        before = snap(w)
        t = time.perf_counter()
        rc, err = b.run(cargs, env=env)
        took = time.perf_counter() - t
        after = snap(w)
        changed = sorted(k.replace(str(w) + "/", "") for k in set(before) | set(after) if before.get(k) != after.get(k))
        if expect == 0:  # a command that succeeds may create its outputs, never change what was there
            changed = [c for c in changed if str(w / c) in before]
        errlines = [e for e in err.strip().splitlines() if e.strip()]
        tb = "Traceback" in err
        ok = rc == expect and not tb and len(errlines) <= 1 and not changed
        if not args.quiet:
            print(f"{'ok ' if ok else 'BAD'} {took:5.1f} s  {grp} | {name}", file=sys.stderr, flush=True)
        rows.append(
            {
                "group": grp,
                "case": name,
                "ok": ok,
                "rc": rc,
                "expected": expect,
                "stderr_lines": len(errlines),
                "traceback": tb,
                "changed": changed,
                "seconds": round(took, 2),
                "last": errlines[-1][:200] if errlines else "",
            }
        )
        if expect == 0:  # what it created goes, so that the next case starts from the same folder
            for k in set(after) - set(before):
                p = Path(k)
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                elif p.exists() or p.is_symlink():
                    p.unlink(missing_ok=True)
    for r in rows:
        if not args.quiet or not r["ok"]:
            print(
                f"{'ok ' if r['ok'] else 'BAD'} | {r['group']} | {r['case']} | rc={r['rc']} | lines={r['stderr_lines']} | "
                f"tb={r['traceback']} | changed={r['changed']} | {r['seconds']:.1f} s | {r['last']}"
            )
    groups: dict[str, list[int]] = {}
    for r in rows:
        g = groups.setdefault(r["group"], [0, 0])
        g[0] += 1
        g[1] += r["ok"]
    print("\n| group | cases | handled | defective |\n|---|---|---|---|")
    for g, (n, ok) in groups.items():
        print(f"| {g} | {n} | {ok} | {n - ok} |")
    total, handled = len(rows), sum(r["ok"] for r in rows)
    print(f"| all | {total} | {handled} | {total - handled} |")
    print(
        f"{handled} of {total} handled in {time.perf_counter() - t0:.0f} s ({'fast' if args.fast else 'subprocess'} form)"
    )
    if args.json:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(rows, indent=1))
    if not args.work:
        shutil.rmtree(w, ignore_errors=True)
    return 0 if handled == total else 1


if __name__ == "__main__":
    sys.exit(main())
