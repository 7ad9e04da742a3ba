"""The report's sections of the paper's own tables beside ours: Table III (ISO 9283 repeatability)
and Table IV (the identified parameters, each with its σ, the true value and whether the plan
identifies it), from ``study.json``; every number is read from the study, none computed here."""

from __future__ import annotations

import numpy as np

from fourrrr.calibration import IDENTIFICATION_METHODS, OURS, PAPER
from fourrrr.console import plural
from fourrrr.studies.figures import mean_std_text


def section_table_iii(study: dict, figures: dict[str, str]) -> list[str]:
    """Table III: ISO 9283 repeatability, beside the paper's."""
    feat = study["featured"]
    nrob = len(study["robots"])
    L: list[str] = []
    add = L.append
    iso = feat["iso9283"]
    isum = study["iso_summary"]
    ref3 = study["paper_reference"]["table_iii"]
    add(f"{iso['cycles']} cycles P6 → P1, 1 mm apart, Keyence-like sensor (0.025 µm); RP = l̄ ± 3S [mm].")
    add("")
    add(
        f"| test point | featured robot | {plural(nrob, 'drawn robot')}: l̄ (mean ± std) | 3S (mean ± std) | paper (Table III) |"
    )
    add("|---|---|---|---|---|")
    for j, name in enumerate(iso["names"]):
        pp = ref3.get(name)
        add(
            f"| {name} | {iso['l_bar_mm'][j]:.4f} ± {iso['three_s_mm'][j]:.4f} | {mean_std_text(isum['l_bar_mm'][j], 4)} | "
            f"{mean_std_text(isum['three_s_mm'][j], 4)} | {'—' if pp is None else f'{pp[0]:.4f} ± {pp[1]:.4f}'} |"
        )
    add("")
    return L


def section_table_iv(study: dict, figures: dict[str, str]) -> list[str]:
    """Table IV: the identified parameters."""
    L: list[str] = []
    add = L.append
    L.extend(_table_iv(study))
    add("")
    return L


def _table_iv(study: dict) -> list[str]:
    feat = study["featured"]
    ids = feat["identification"]
    names = study["param_names"]
    true = feat["true_errors"]
    ref = study["paper_reference"]["table_iv"]
    rows = []
    for key, what in (
        (PAPER, "paper's method (one unweighted solve about the nominal model)"),
        (OURS, "ours (noise-weighted, servo-compliant, iterated, truncated SVD)"),
    ):
        d = ids[key]
        rows.append(
            f"- {what}: rank {d['rank']} of {len(names)}, condition number {d['condition_number']:.3g}, "
            f"residual RMS δx {d['residual_rms'][0] * 1e3:.2f} µm, δy {d['residual_rms'][1] * 1e3:.2f} µm, "
            f"δφ {np.degrees(d['residual_rms'][2]) * 1e3:.3f} m°."
        )
    rows.append(
        f"- Not identifiable at φ = 0 ({len(ids['ours']['null_combinations'])} directions, minimum-norm "
        f"solution taken): " + "; ".join(f"`{c}`" for c in ids["ours"]["null_combinations"]) + "."
    )
    rows.append("")
    # the paper's Table IV is its 4RRR's: beside another robot's parameters it would read as theirs
    paper_robot = study["config"].get("robot", "paper-4rrr") == "paper-4rrr"
    rows.append(
        "Identified value ± σ (σ from the tracker noise) [mrad, µm]; *true*: the simulated robot's error; "
        "identifiable: the parameter's axis has no component in the null space of the plan"
        + ("; last column: the paper's Table IV as printed (its units and row labels)." if paper_robot else ".")
    )
    rows.append("")
    rows.append(
        "| parameter | true | paper's method ± σ | ours ± σ | identifiable |"
        + (" paper's Table IV |" if paper_robot else "")
    )
    rows.append("|---|---|---|---|---|" + ("---|" if paper_robot else ""))
    for i, n in enumerate(names):
        kind, chain = n.rsplit("_", 1)
        unit = "mrad" if kind in ("dalpha", "dbeta") else "µm"
        pv = ref.get(kind)
        pv_s = "—" if pv is None else f"{pv[1][int(chain) - 1]:.4f} {pv[0]}"
        cells = []
        for key in IDENTIFICATION_METHODS:
            d = ids[key]
            std = d["std"][i]
            cells.append(f"{d['errors'][i] * 1e3:.2f} ± {'—' if std is None else f'{std * 1e3:.2f}'}")
        ok = ids["ours"]["identifiable"][i]
        rows.append(
            f"| {n} ({unit}) | {true[i] * 1e3:.2f} | {cells[0]} | {cells[1]} | {'yes' if ok else 'no'} |"
            + (f" {pv_s} |" if paper_robot else "")
        )
    return rows
