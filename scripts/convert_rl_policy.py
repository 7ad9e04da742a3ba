"""One-time conversion of an RL policy saved as an SB3 zip (model file format 1) into the deployable
format: the actor's weights as plain tensors + its architecture in the JSON, the zip kept beside
as the training sidecar (``fourrrr.rl.save_policy``). Run once, on the committed, trusted files:

    python scripts/convert_rl_policy.py                      # models/rl_policy.* as of --rev
    python scripts/convert_rl_policy.py --rev b8b0883 --base models/residual_mlp.json --out models/rl_policy.json

It **unpickles the zip** (that is what SB3's loader does), so it reads the old files from a git
revision of this repository, never from a path a user hands it. Before writing it checks:

- the old JSON's checksum (format 1: SHA-256 of the payload) and the zip's SHA-256 in it;
- that the old base file of that revision is the one the policy pinned (file and payload digests);
- that the current base (``--base``) is that same model re-saved: its payload equals the old one
  but for the weights file's name (``weights_sha256``, the bytes, must be equal) and versions;
- that the exported actor's actions equal SB3's ``predict`` bit for bit on 10,000 observations.

Metadata (training config, evaluation figures, budget, seed, env options) is kept; the old
hashes go under ``converted``. Afterwards it prints the largest difference between the converted
policy's commands and the SB3 model's on P1..P8 and a 25 x 25 grid over the 120 mm square.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import subprocess
import warnings
import zipfile
from pathlib import Path

import numpy as np

from fourrrr import rl
from fourrrr.compensation import ModelFileError, load_compensator, read_model_file
from fourrrr.measure import TEST_POINTS
from fourrrr.rl.actor import PolicyNet

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REV = "b8b0883"  # last commit with models/rl_policy.{json,zip} in the SB3-only format 1
GRID_SIDE = 25  # the dense grid of `fourrrr evaluate` [-]
GRID_HALF_WIDTH_MM = 60.0  # over the calibration plan's 120 mm square [mm]
CHECK_OBSERVATIONS = 10_000  # random observations the exported actor is checked on [-]
# payload fields of format 1 that the new format replaces (the zip is now a content-addressed sidecar)
_SUPERSEDED = ("zip_file", "zip_sha256", "policy_weights_sha256", "base_sha256", "base_payload_sha256", "versions")


def git_bytes(rev: str, path: str) -> bytes:
    return subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True).stdout


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def v1_payload(data: bytes, what: str, kind: str) -> dict:
    """The payload of a format-1 model file, its checksum (SHA-256 of the sorted-key payload) verified."""
    doc = json.loads(data)
    if doc.get("format") != "fourrrr-compensator" or doc.get("format_version") != 1 or doc.get("kind") != kind:
        raise SystemExit(f"{what}: not a format-1 {kind} file")
    if sha(json.dumps(doc["payload"], sort_keys=True).encode()) != doc["sha256"]:
        raise SystemExit(f"{what}: format-1 checksum mismatch")
    return doc["payload"]


def v1_base_digest(payload: dict) -> str:
    """The base digest format-1 policies were saved with: the payload but its versions, sorted-key JSON
    (``fourrrr.rl.base_digest`` now also leaves out the sidecars' names)."""
    return sha(json.dumps({k: v for k, v in payload.items() if k != "versions"}, sort_keys=True).encode())


def grid() -> np.ndarray:
    g = np.linspace(-GRID_HALF_WIDTH_MM, GRID_HALF_WIDTH_MM, GRID_SIDE)
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rev", default=DEFAULT_REV, help=f"git revision of the old files (default {DEFAULT_REV})")
    ap.add_argument("--old", default="models/rl_policy", help="old policy, repository path without suffix")
    ap.add_argument("--old-base", default="models/residual_mlp.json", help="old base file, repository path")
    ap.add_argument("--base", default="models/residual_mlp.json", help="the current base file (re-saved)")
    ap.add_argument("--out", default="models/rl_policy.json", help="the converted policy's JSON")
    args = ap.parse_args()

    old_json = git_bytes(args.rev, args.old + ".json")
    payload = v1_payload(old_json, f"{args.rev}:{args.old}.json", rl.KIND)
    zdata = git_bytes(args.rev, args.old + ".zip")
    if sha(zdata) != payload["zip_sha256"]:
        raise SystemExit(f"{args.rev}:{args.old}.zip does not match the zip_sha256 of its JSON")
    with zipfile.ZipFile(io.BytesIO(zdata)) as z:
        if sha(z.read("policy.pth")) != payload["policy_weights_sha256"]:
            raise SystemExit("policy.pth in the zip does not match policy_weights_sha256")

    old_base = git_bytes(args.rev, args.old_base)
    old_base_payload = v1_payload(old_base, f"{args.rev}:{args.old_base}", "residual-mlp")
    if sha(old_base) != payload["base_sha256"] or v1_base_digest(old_base_payload) != payload["base_payload_sha256"]:
        raise SystemExit(f"{args.rev}:{args.old_base} is not the base the policy was trained on")
    _, base_payload = read_model_file(args.base)
    renamed = {"weights_file", "versions"}  # what re-saving changes without changing the model
    differ = sorted(
        k
        for k in (set(base_payload) | set(old_base_payload)) - renamed
        if base_payload.get(k) != old_base_payload.get(k)
    )
    if differ:
        raise SystemExit(f"{args.base} is not the policy's base re-saved: {', '.join(differ)} differ")

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rl.UnpicklingWarning)  # trusted: a committed file of this repository
        model = rl.sb3_from_zip(
            zdata,
            payload["algorithm"],
            trust=True,
            what=f"{args.rev}:{args.old}.zip",
            critic=payload.get("training", {}).get("critic"),
        )
    actor = PolicyNet.from_sb3(model)
    obs = np.random.default_rng(0).uniform(-1.0, 1.0, (CHECK_OBSERVATIONS, actor.architecture["obs_size"]))
    want, _ = model.predict(obs.astype(np.float32), deterministic=True)
    got, _ = actor.predict(obs.astype(np.float32))
    if not np.array_equal(want, got):
        raise SystemExit(f"exported actor differs from SB3's predict by up to {np.max(np.abs(want - got)):.3g}")

    extra = {k: v for k, v in payload.items() if k not in _SUPERSEDED}
    extra["converted"] = {
        "from_json_sha256": sha(old_json),
        "from_zip_sha256": payload["zip_sha256"],
        "from_policy_weights_sha256": payload["policy_weights_sha256"],
        "trained_base_sha256": payload["base_sha256"],
        "trained_base_payload_sha256": payload["base_payload_sha256"],
        "trained_versions": payload["versions"],
        "note": f"actor exported from the SB3 zip of {args.rev} (scripts/convert_rl_policy.py); predictions equal "
        f"SB3's bit for bit; the base is the same model re-saved (weights file renamed)",
    }
    out = Path(args.out)
    rl.save_policy(
        actor,
        out,
        base_file=args.base,
        algorithm=payload["algorithm"],
        action_scale_rad=payload["action_scale_rad"],
        extra=extra,
        training_zip=zdata,
    )
    legacy = out.with_suffix(".zip")
    if legacy.is_file() and legacy.read_bytes() == zdata:
        legacy.unlink()  # now kept as the content-addressed training sidecar
        print(f"removed {legacy} (the same bytes are the training sidecar now)")

    new = load_compensator(out)
    if not isinstance(new.model, PolicyNet):
        raise SystemExit("the converted policy did not load as plain tensors")
    old = rl.RLCompensator(model, new.base, payload["action_scale_rad"], payload)
    worst = 0.0
    for name, t in (("P1..P8", TEST_POINTS), (f"{GRID_SIDE}x{GRID_SIDE} grid", grid())):
        home = np.zeros_like(t)
        for how, a, b in (
            ("as a sequence", new.command(t), old.command(t)),
            ("each from home", new.command_from(t, home), old.command_from(t, home)),
        ):
            d = float(np.max(np.abs(a - b)))
            worst = max(worst, d)
            print(f"{name}, {how}: max |command difference| = {d:.3g} rad")
    print(f"wrote {out}: {new.meta['weights_file']} + {new.meta['training_zip_file']}; max difference {worst:.3g} rad")
    return 0 if worst == 0.0 else 1


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except ModelFileError as exc:
        raise SystemExit(f"convert_rl_policy.py: error: {exc}") from None
