"""``fourrrr report`` / ``python -m fourrrr.studies.report``: the paper's tables and figures reproduced, the
new methods beside them, over many robots with error bars.

    fourrrr report --preset paper --robots 10 --out reports/paper
    fourrrr report --robot 3rrr-120 --robots 10          # any robot description file (SPEC §11)

runs (or resumes) the multi-robot study of :mod:`fourrrr.studies.runner` into ``<out>/cache`` and
``<out>/study.json``, then writes ``<out>/report.md`` and its PNG figures (:mod:`fourrrr.studies.figures`). The writer only formats:
every number in ``report.md`` is read from ``study.json``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import cast

from fourrrr.io.files import atomic_write_bytes, read_json_file
from fourrrr.studies.figures import (
    FIGURES,
    fig_error_map,
    fig_gesi,
    fig_heldout,
    fig_learning_curve,
    fig_study_rms,
)
from fourrrr.studies.report_sections import markdown


def write_report(out_dir: str | os.PathLike) -> Path:
    """Write ``report.md`` and the figures from ``<out>/study.json``; returns the report path."""

    out = Path(out_dir)
    study = cast(dict, read_json_file(out / "study.json", "study file"))  # bounded, regular files only
    fm = [m for m in study["featured"]["held_out"]["stats"]]
    study["methods_featured"] = fm
    figs = {f: f for f in FIGURES}
    fig_error_map(study, "dx", out / "fig13_dx.png")
    fig_error_map(study, "dy", out / "fig14_dy.png")
    fig_error_map(study, "dphi", out / "fig15_dphi.png")
    fig_heldout(study, out / "fig16_heldout.png")
    fig_gesi(study, "fig5", out / "gesi_fig5.png")
    fig_gesi(study, "fig6", out / "gesi_fig6.png")
    fig_study_rms(study, out / "study_rms.png")
    fig_learning_curve(study, out / "learning_curve.png")
    path = out / "report.md"
    atomic_write_bytes(path, markdown(study, figs).encode())
    return path


if __name__ == "__main__":
    from fourrrr.studies.report_cli import main

    sys.exit(main())
