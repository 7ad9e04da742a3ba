"""Relabel the shipped models' robot preset after issue 27's rename (run once; kept to show how).

Issue 27 gave the ``"paper"`` preset its reducers' dead band; the robot the shipped models were
trained on, bit for bit the former ``"paper"``, is now ``"paper-no-backlash"``. This rewrites the
preset fields of ``models/residual_mlp.json``, ``models/residual_mlp_3rrr-120.json`` and
``models/rl_policy.json`` (or of the files given) to the new name. Nothing else of a payload changes; each envelope keeps
its format version and gets its checksum recomputed, and the policy's pins of its base (file and
payload SHA-256) follow the relabelled base. Weights files are untouched.

    python scripts/relabel_presets.py            # rewrites src/fourrrr/models/*.json in place
    python scripts/relabel_presets.py --check    # exit 1 if any shipped file still says "paper"
    python scripts/relabel_presets.py my.json my_policy.json   # your own files from before the rename

Only for a file trained on the robot the "paper" preset was before the rename: the script cannot tell
a file from before it from one trained on today's "paper" robot (with its dead band).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from fourrrr.io.model_file import _digest
from fourrrr.rl.policy_file import base_digest, sha256_file
from fourrrr.robots import NO_BACKLASH_PRESET

MODELS = Path(__file__).resolve().parents[1] / "src" / "fourrrr" / "models"
SHIPPED = ("residual_mlp.json", "residual_mlp_3rrr-120.json", "rl_policy.json")
OLD = "paper"
#: Where a model file records the preset it was trained on (paths into its payload).
PRESET_FIELDS = (("source", "preset"), ("training", "preset"), ("env_options", "preset"))


def stale(doc: dict) -> list[tuple[str, str]]:
    """The preset fields of ``doc``'s payload that still say the old name."""
    return [
        f for f in PRESET_FIELDS if isinstance(doc["payload"].get(f[0]), dict) and doc["payload"][f[0]].get(f[1]) == OLD
    ]


def write(path: Path, doc: dict) -> None:
    doc = {k: v for k, v in doc.items() if k != "sha256"}
    doc["sha256"] = _digest(doc, doc["format_version"])  # the file keeps its format
    # the library refuses to write into its own package (its commands never do); this maintainer
    # script does so on purpose, atomically all the same
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(json.dumps(doc, indent=1, allow_nan=False).encode())
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "files", nargs="*", type=Path, help="model files made before the rename (default: the shipped three)"
    )
    ap.add_argument("--check", action="store_true", help="only report files that still carry the old name")
    args = ap.parse_args(argv)
    paths = args.files or [MODELS / n for n in SHIPPED]
    docs = {p: json.loads(p.read_text()) for p in paths}
    # a policy pins its base's digest: the bases are relabelled first
    order = sorted(paths, key=lambda p: docs[p].get("kind") == "rl-policy")
    left = []
    for path in order:
        doc = docs[path]
        todo = stale(doc)
        left += [f"{path.name}: {'.'.join(f)}" for f in todo]
        if args.check or not todo:
            continue
        for outer, inner in todo:
            doc["payload"][outer][inner] = NO_BACKLASH_PRESET
        if doc.get("kind") == "rl-policy":
            base = path.parent / doc["payload"]["base_file"]
            doc["payload"]["base_sha256"] = sha256_file(base)
            doc["payload"]["base_payload_sha256"] = base_digest(base)
        write(path, doc)
        print(f"{path}: {', '.join('.'.join(f) for f in todo)} -> {NO_BACKLASH_PRESET!r}")
    if args.check and left:
        print("still 'paper': " + "; ".join(left))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
