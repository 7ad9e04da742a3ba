"""Global error sensitivity index (GESI) of an n-RRR (paper Eqs. 9–10, Figs. 5–6; SPEC §4).

For DOF i (δx, δy, δφ) and error source j (the 7n parameters of SPEC §2, §11), the local
contribution of source j at a pose is ``|Je_ij δd_j|``; the GESI is its workspace mean over
the robot's study square (the paper's 4RRR: 160 mm × 160 mm, |x|, |y| ≤ 80 mm, φ = 0),
normalised per point by the DOF's error (see :func:`gesi` for the normalisation actually used
and why).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.io.files import save_figure
from fourrrr.model.description import Workspace
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import CHAIN_PARAMS, PARAMS_PER_CHAIN, Geometry

DOF_NAMES: tuple[str, ...] = ("x", "y", "phi")
STUDY_HALF_WIDTH_MM = Workspace().half_width_mm  # the paper's study square, |x|, |y| <= 80 mm [mm]
DOF_LABELS: tuple[str, ...] = ("δx", "δy", "δφ")

#: The paper's Fig. 5 and Fig. 6 settings: (angle error [°], length error [mm]).
FIG5_SETTINGS = (0.01, 0.01)
FIG6_SETTINGS = (0.05, 0.01)

_KIND_COLOURS = {
    "dalpha": "#d62728",
    "dL1": "#1f77b4",
    "dbeta": "#ff7f0e",
    "dL3": "#2ca02c",
    "dXO": "#9467bd",
    "dYO": "#8c564b",
    "dL2": "#17becf",
}


def _dof_index(dof: int | str) -> int:
    if isinstance(dof, str):
        try:
            return DOF_NAMES.index(dof)
        except ValueError:
            raise InputError(f"unknown DOF {dof!r}; expected one of {', '.join(DOF_NAMES)}") from None
    if dof not in (0, 1, 2):
        raise InputError(f"DOF index must be 0, 1 or 2, got {dof!r}")
    return int(dof)


@dataclass(frozen=True)
class GesiResult:
    """GESI of the 7n error sources of an n-chain robot for the three DOFs.

    values: shape (3, 7n), rows δx, δy, δφ; each row sums to 1 (share of the DOF's
    worst-case error, workspace mean). names: the 7n parameter names (``Geometry.param_names``).
    angle_error_rad / length_error_mm: the error magnitudes used; n_grid, half_width_mm:
    the workspace grid; weighted: Je_W (True) or the paper's Je (False).
    """

    values: npt.NDArray[np.float64]
    names: tuple[str, ...]
    angle_error_rad: float
    length_error_mm: float
    n_grid: int
    half_width_mm: float
    weighted: bool

    @property
    def n_chains(self) -> int:
        """Chains of the robot (7 sources each)."""
        return self.values.shape[1] // PARAMS_PER_CHAIN

    def by_chain_kind(self) -> npt.NDArray[np.float64]:
        """values reshaped to (3 DOF, n chains, 7 kinds)."""
        return self.values.reshape(3, self.n_chains, PARAMS_PER_CHAIN)

    def kind_shares(self, dof: int | str) -> dict[str, float]:
        """Share of each parameter kind (summed over chains) in one DOF."""
        s = self.by_chain_kind()[_dof_index(dof)].sum(axis=0)
        return {k: float(v) for k, v in zip(CHAIN_PARAMS, s, strict=False)}

    def dominant_kind(self, dof: int | str) -> str:
        """The parameter kind (e.g. ``"dalpha"``) with the largest total share in one DOF."""
        shares = self.kind_shares(dof)
        return max(shares, key=shares.__getitem__)

    def dalpha_share(self, dof: int | str) -> float:
        """Total share of the n actuated-joint offsets dalpha_n in one DOF."""
        return self.kind_shares(dof)["dalpha"]

    def chain_shares(self, dof: int | str) -> npt.NDArray[np.float64]:
        """Share of each chain (all 7 of its sources) in one DOF, shape (n,)."""
        return self.by_chain_kind()[_dof_index(dof)].sum(axis=1)

    def dominant_chains(self, dof: int | str, k: int = 2) -> tuple[int, ...]:
        """The ``k`` chains (1-based, ascending) with the largest share in one DOF."""
        s = self.chain_shares(dof)
        top = np.argsort(-s, kind="stable")[:k]
        return tuple(sorted(int(c) + 1 for c in top))

    def top_sources(self, dof: int | str, k: int = 3) -> list[tuple[str, float]]:
        """The ``k`` largest single sources of one DOF, as (name, GESI), largest first."""
        row = self.values[_dof_index(dof)]
        order = np.argsort(-row, kind="stable")[:k]
        return [(self.names[j], float(row[j])) for j in order]

    def table(self) -> str:
        """Compact text table: per DOF the dalpha share, dominant chains and top-3 sources."""
        width = max(27, 6 * self.n_chains - 1)  # the chain shares' column (27 for the paper's 4RRR)
        lines = [
            f"GESI  angle errors {np.degrees(self.angle_error_rad):.3g}°, length errors "
            f"{self.length_error_mm:.3g} mm, {self.n_grid}×{self.n_grid} grid over ±{self.half_width_mm:g} mm, "
            f"{'Je_W (servo-weighted)' if self.weighted else 'Je (paper)'}",
            f"{'DOF':<4} {'dalpha':>7}  {f'chains 1..{self.n_chains}':<{width}}  top 3 sources",
        ]
        for i, label in enumerate(DOF_NAMES):
            ch = " ".join(f"{v:.3f}" for v in self.chain_shares(i))
            top = ", ".join(f"{n} {v:.3f}" for n, v in self.top_sources(i))
            lines.append(f"{label:<4} {self.dalpha_share(i):7.3f}  {ch:<{width}}  {top}")
        return "\n".join(lines)


def workspace_grid(n_grid: int = 41, half_width_mm: float = STUDY_HALF_WIDTH_MM) -> npt.NDArray[np.float64]:
    """Poses of an n_grid × n_grid grid over the square |x|, |y| ≤ half_width_mm, φ = 0; (n², 3)."""
    if n_grid < 2:
        raise InputError(f"n_grid must be >= 2, got {n_grid}")
    if not np.isfinite(half_width_mm) or half_width_mm <= 0:
        raise InputError(f"half_width_mm must be positive and finite, got {half_width_mm}")
    v = np.linspace(-half_width_mm, half_width_mm, n_grid)
    x, y = np.meshgrid(v, v, indexing="xy")
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def gesi(
    geometry: Geometry,
    angle_error_rad: float,
    length_error_mm: float,
    n_grid: int = 41,
    half_width_mm: float | None = None,
    weighted: bool = False,
) -> GesiResult:
    """GESI (Eq. 10) of the robot's 7n error sources over its workspace square.

    Every angle error source (dalpha_n, dbeta_n) is set to ``angle_error_rad`` [rad] and
    every length error (dL1_n, dL3_n, dXO_n, dYO_n, dL2_n) to ``length_error_mm`` [mm], as in
    the paper's Figs. 5–6. ``Je`` (``weighted=False``, the paper's) or ``Je_W``
    (``weighted=True``, with the robot's relative stiffnesses) comes from
    :func:`fourrrr.model.error_model.transfer_matrix`, evaluated in one batched call on an
    ``n_grid`` × ``n_grid`` grid over |x|, |y| ≤ ``half_width_mm``, φ = 0 (default: the robot's
    study square, ``workspace.half_width_mm``; the paper's: 80 mm).

    Normalisation. Eq. 10 divides ``|Je_ij δd_j|`` by ``|δX_i|``, which the paper does not
    define. Read as the signed total ``δX_i = Σ_j Je_ij δd_j``, it is ill-posed here: with all
    errors equal and positive, the contributions cancel by the robot's symmetry (at the
    centre δX vanishes to rounding), so the ratio blows up near the centre and the workspace
    mean is dominated by a few near-zero denominators. We therefore normalise by the
    *worst-case* total ``Σ_j |Je_ij δd_j|`` at each point (all contributions adding up, the
    paper's stated aim "to obtain the maximum error"). The GESI of source j for DOF i is then
    its workspace-mean share of that DOF's worst-case error: dimensionless, in [0, 1], and
    the 7n values of each DOF sum to 1.

    Returns a :class:`GesiResult` holding the (3, 7n) array (rows δx, δy, δφ).
    """
    for label, v in (("angle_error_rad", angle_error_rad), ("length_error_mm", length_error_mm)):
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"{label} must be positive and finite, got {v}")
    if half_width_mm is None:
        half_width_mm = geometry.robot.workspace.half_width_mm
    poses = workspace_grid(n_grid, half_width_mm)
    je = transfer_matrix(geometry, poses, weighted=weighted)  # (m, 3, 7n)
    dd = np.where(geometry.is_angle, angle_error_rad, length_error_mm)
    contrib = np.abs(je * dd[None, None, :])  # (m, 3, 7n)
    total = contrib.sum(axis=2, keepdims=True)
    values = (contrib / total).mean(axis=0)
    return GesiResult(
        values=values,
        names=geometry.param_names,
        angle_error_rad=float(angle_error_rad),
        length_error_mm=float(length_error_mm),
        n_grid=int(n_grid),
        half_width_mm=float(half_width_mm),
        weighted=bool(weighted),
    )


def plot_gesi(result: GesiResult, path: str | os.PathLike, title: str | None = None, dpi: float = 100) -> Path:
    """Bar charts of the GESI like the paper's Fig. 5/6: panels δx, δy, δφ, 7n bars each,
    grouped in n chains and coloured by parameter kind; 12 × 10 in at ``dpi`` (wider beyond four
    chains). Written atomically to ``path`` (PNG)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    path = Path(path)
    n = result.n_chains
    if title is None:
        title = (
            f"{n}RRR GESI (angle errors {np.degrees(result.angle_error_rad):.3g}°, "
            f"length errors {result.length_error_mm:.3g} mm)"
        )
    gap = 1.0  # spacing between chain groups [bar widths]
    xpos = np.array([c * (PARAMS_PER_CHAIN + gap) + k for c in range(n) for k in range(PARAMS_PER_CHAIN)])
    kinds = [CHAIN_PARAMS[j % PARAMS_PER_CHAIN] for j in range(len(result.names))]
    colours = [_KIND_COLOURS[k] for k in kinds]
    tick_labels = list(result.names)

    fig = Figure(figsize=(max(12.0, 3.0 * n), 10), dpi=dpi)
    axes = fig.subplots(3, 1)
    for i, ax in enumerate(axes):
        row = result.values[i]
        ax.bar(xpos, row, color=colours, width=0.8, edgecolor="black", linewidth=0.4)
        ax.set_ylabel(f"GESI to {DOF_LABELS[i]}")
        ax.set_title(
            f"({'abc'[i]}) GESI to {DOF_LABELS[i]}  (dalpha share {result.dalpha_share(i):.2f})",
            fontsize=10,
            loc="left",
        )
        ax.set_xticks(xpos)
        ax.set_xticklabels(tick_labels, rotation=90, fontsize=7)
        ax.set_xlim(xpos[0] - 1, xpos[-1] + 1)
        ax.set_ylim(0, max(float(row.max()) * 1.15, 1e-12))
        ax.grid(axis="y", alpha=0.3)
        for c in range(n):
            centre = c * (PARAMS_PER_CHAIN + gap) + (PARAMS_PER_CHAIN - 1) / 2
            ax.text(
                centre, 1.0, f"chain {c + 1}", transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=9
            )
            if c:
                ax.axvline(c * (PARAMS_PER_CHAIN + gap) - (gap + 1) / 2, color="grey", linewidth=0.6)
    handles = [Patch(facecolor=_KIND_COLOURS[k], edgecolor="black", label=k) for k in CHAIN_PARAMS]
    fig.legend(handles=handles, loc="lower center", ncol=len(CHAIN_PARAMS), frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))

    save_figure(fig, path)
    return path


def figures(
    out_dir: str | os.PathLike,
    geometry: Geometry | None = None,
    n_grid: int = 41,
    weighted: bool = False,
) -> dict[str, GesiResult]:
    """Write ``gesi_fig5.png`` (0.01°, 0.01 mm) and ``gesi_fig6.png`` (0.05°, 0.01 mm) into
    ``out_dir``; return the results keyed ``"fig5"``, ``"fig6"``. geometry: the robot's geometry
    (its robot is in it; default the paper's nominal 4RRR); any robot is plotted with its n chains
    over its study square."""
    g = Geometry.nominal() if geometry is None else geometry
    out = Path(out_dir)
    results: dict[str, GesiResult] = {}
    for key, (deg, mm) in (("fig5", FIG5_SETTINGS), ("fig6", FIG6_SETTINGS)):
        res = gesi(g, np.radians(deg), mm, n_grid=n_grid, weighted=weighted)
        fig_no = key[-1]
        plot_gesi(
            res,
            out / f"gesi_{key}.png",
            title=f"Fig. {fig_no}: {g.n_chains}RRR GESI (angle errors {deg:g}°, length errors {mm:g} mm)",
        )
        results[key] = res
    return results
