"""The residual MLP ensemble in torch: its parameters, forward pass, hyper-parameters and training.

Trained full batch (Adam, float64; a campaign of more than ``MLP_BATCH_ROWS`` rows in seeded
batches of that many) on the measured poses with a loss weighted by the fit's noise weights (``measure.row_weights``), with weight decay, as an ensemble of ``ensemble`` members with
different initialisations; the ensemble spread is one term of the predictive σ
(``LearnedCompensator.predict_sigma``). Training is deterministic: same data and seed give
byte-identical weights.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import EPS_SCALE_RAD
from fourrrr.console import Option, bar_disabled, check_fields
from fourrrr.errors import InputError
from fourrrr.measure import row_weights

MAX_HYPERPARAMETER = 10**7  # the largest epochs, ensemble, hidden or harmonics a run takes (far past any use) [-]
MAX_LEARNING_RATE = 1.0  # Adam's step is about lr in every weight: past 1 it only diverges [-]
MAX_WEIGHT_DECAY = 1e6  # noise units; a million times the data term is a network held at zero [-]
MLP_BATCH_ROWS = 4096  # rows of a training step; a campaign up to this size trains full batch [-]
POSE_OUT_SCALE = np.array([1e-2, 1e-2, 1e-4])  # network output units of the pose residual [mm, mm, rad]


def noise_weights() -> npt.NDArray[np.float64]:
    """1/σ per pose DOF for the loss: the fit's weights in x, y [1/mm] and φ [1/rad], shape (3,)."""
    return row_weights(1)


def torch_module():
    import torch

    return torch


def set_deterministic(mode: bool, warn_only: bool = False) -> None:
    """Make torch's ops deterministic (or not). ``torch.use_deterministic_algorithms`` also sets a
    flag of the ``torch.compile`` back end and imports it for that (2.3 s in each process that
    trains, measured on 2 cores); nothing here compiles, so the ops' flag alone is set where this
    torch has it."""
    torch = torch_module()
    setter = getattr(torch._C, "_set_deterministic_algorithms", None)
    if setter is None:  # a torch without the private setter: the public call, inductor import and all
        torch.use_deterministic_algorithms(mode, warn_only=warn_only)
    else:
        setter(mode, warn_only=warn_only)


def initial_params(kind: str, n_members: int, width: int, hidden: int, seed: int, n_chains: int) -> dict[str, Any]:
    """Initial parameters of an ensemble, each member from its own generator (seed, member); the
    structured variant has one network per chain (``n_chains`` of them, stacked)."""
    torch = torch_module()
    shape_out = (n_chains,) if kind == "structured" else ()
    out_dim = 1 if kind == "structured" else 3
    w1, b1, w2, b2, lin = [], [], [], [], []
    for m in range(n_members):
        g = torch.Generator().manual_seed(int(seed) * 1000 + m)
        s1 = 1.0 / np.sqrt(width)
        w1.append((torch.rand(*shape_out, width, hidden, generator=g, dtype=torch.float64) * 2 - 1) * s1 * 2)
        b1.append(torch.rand(*shape_out, hidden, generator=g, dtype=torch.float64) * 2 - 1)
        # zero read-out: an untrained member predicts no error at all (no harm before it has learned)
        w2.append(torch.zeros(*shape_out, hidden, out_dim, dtype=torch.float64))
        b2.append(torch.zeros(*shape_out, out_dim, dtype=torch.float64))
        lin.append(torch.zeros(*shape_out, width, out_dim, dtype=torch.float64))
    return {
        "w1": torch.stack(w1),
        "b1": torch.stack(b1),
        "w2": torch.stack(w2),
        "b2": torch.stack(b2),
        "lin": torch.stack(lin),
    }


def ensemble_forward(kind: str, params: dict[str, Any], x):
    """Ensemble forward. structured: x (m, n, F) -> (E, m, n), n chains; pose: x (m, F) -> (E, m, 3).
    structured, G fits at once (``grouped.fit_ensembles``): x (G, m, n, F) and every parameter with a
    leading G axis -> (G, E, m, n)."""
    torch = torch_module()
    if kind == "structured":  # "..." is the fits' axis, where there is one; b1/b2 broadcast over the rows
        h = torch.tanh(torch.einsum("...ncf,...ecfh->...ench", x, params["w1"]) + params["b1"].unsqueeze(-3))
        y = torch.einsum("...ench,...echo->...enco", h, params["w2"]) + params["b2"].unsqueeze(-3)
        y = y + torch.einsum("...ncf,...ecfo->...enco", x, params["lin"])
        # the linear Fourier joint error of the re-identification, fixed: the MLP learns what it misses
        return y[..., 0] + torch.einsum("...ncf,...cf->...nc", x, params["prior"]).unsqueeze(-3)
    h = torch.tanh(torch.einsum("nf,efh->enh", x, params["w1"]) + params["b1"][:, None])
    return (
        torch.einsum("enh,eho->eno", h, params["w2"])
        + params["b2"][:, None]
        + torch.einsum("nf,efo->eno", x, params["lin"])
    )


@dataclass(frozen=True)
class Hyperparameters:
    """The residual MLP's training hyper-parameters: the one place their defaults live (the
    training script, the pipeline and the report study take them from here)."""

    epochs: Annotated[int, Option(high=MAX_HYPERPARAMETER)] = 1500
    """full-batch Adam steps per ensemble"""
    ensemble: Annotated[int, Option(low=1, high=MAX_HYPERPARAMETER)] = 5
    """ensemble members (different initialisations); their spread is one term of the predictive σ"""
    hidden: Annotated[int, Option(low=1, high=MAX_HYPERPARAMETER)] = 16
    """hidden units per MLP"""
    harmonics: Annotated[int, Option(low=1, high=MAX_HYPERPARAMETER)] = 12
    """Fourier harmonics of each chain's joint angle (structured variant; with --select, the
    cross-validation chooses among 2..16 instead)"""
    lr: Annotated[float, Option(high=MAX_LEARNING_RATE)] = 1e-2
    """Adam learning rate"""
    weight_decay: Annotated[float, Option(high=MAX_WEIGHT_DECAY)] = 1e-1
    """L2 penalty on the network weights (in units of the noise-weighted loss); with --select, the
    cross-validation's choice replaces it"""
    select: bool = True
    """structured variant: choose the Fourier size, the MLP and its weight decay by cross-validation
    (False: train ``harmonics`` and ``weight_decay`` as given)"""

    def __post_init__(self) -> None:
        # every value checked where it is made, before any work: a run cannot fail (or write) halfway;
        # the ranges are the fields' (a subclass's too: the training script's options)
        check_fields(self)
        if self.lr == 0:  # a range's bounds are inclusive; Adam's step size must not be
            raise InputError(f"lr (--lr) is {self.lr!r}, must be a finite number > 0")
        if not isinstance(self.select, (bool, np.bool_)):
            raise InputError(f"select (--select / --no-select) is {self.select!r}, must be true or false")


HYPERPARAMETERS = tuple(Hyperparameters.__dataclass_fields__)
DEFAULTS = Hyperparameters()


@dataclass(frozen=True)
class MLPTrainConfig(Hyperparameters):
    """One training run: hyper-parameters, variant, seed."""

    variant: str = "structured"
    seed: int = 0
    progress: bool = False

    @classmethod
    def of(cls, hp: Hyperparameters, *, variant: str, seed: int, progress: bool = False) -> MLPTrainConfig:
        """The run of hyper-parameters ``hp`` for ``variant`` and ``seed``."""
        return cls(**asdict(hp), variant=variant, seed=seed, progress=progress)

    def to_dict(self) -> dict:
        return {
            k: getattr(self, k)
            for k in ("variant", "ensemble", "hidden", "harmonics", "epochs", "lr", "weight_decay", "seed", "select")
        }


@contextmanager
def training_torch():
    """torch as training needs it: one thread and deterministic ops, the caller's settings restored
    after (yields the torch module)."""
    torch = torch_module()
    threads = torch.get_num_threads()
    det = (torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled())
    torch.set_num_threads(1)
    set_deterministic(True)
    try:
        yield torch
    finally:
        torch.set_num_threads(threads)
        set_deterministic(*det)  # the caller's setting, as it was


def adam_steps(
    params: dict[str, Any], step_loss: Callable[[], tuple[Any, Any]], cfg: MLPTrainConfig, desc: str
) -> npt.NDArray[np.float64]:
    """``cfg.epochs`` Adam steps at ``cfg.lr`` on ``params`` (leaf tensors with ``requires_grad``):
    each minimises the first tensor ``step_loss()`` returns; the second, a data loss summed over the
    ``cfg.ensemble`` members (a scalar, or one per fit of several), is read every 100 steps (the bar
    shows its sum). Returns its last reading per member (NaN after no step)."""
    from tqdm import tqdm

    from fourrrr.compensation.residual_mlp import adam

    # torch.optim.Adam(foreach=True)'s arithmetic without torch.optim's import of torch._dynamo
    # (residual_mlp.adam); foreach: one call updates the five parameter tensors
    opt = adam.ForeachAdam(list(params.values()), lr=cfg.lr)
    loss_v = np.array(np.nan)
    bar = tqdm(range(cfg.epochs), desc=desc, unit="step", leave=False, disable=bar_disabled(cfg.progress))
    for step in bar:
        opt.zero_grad()
        loss, data = step_loss()
        loss.backward()
        opt.step()
        if step % 100 == 0 or step == cfg.epochs - 1:
            loss_v = data.detach().numpy() / cfg.ensemble
            bar.set_postfix(loss=f"{float(loss_v.sum()):.3g}")
    return loss_v


def decay_terms(params: dict[str, Any]) -> list[Any]:
    """The tensors weight decay acts on: the weights, not the biases."""
    return [p for k, p in params.items() if k in ("w1", "w2", "lin")]


def fit_ensemble(
    kind: str,
    x: npt.NDArray[np.float64],
    jac: npt.NDArray[np.float64] | None,
    target: npt.NDArray[np.float64],
    cfg: MLPTrainConfig,
    prior: npt.NDArray[np.float64] | None = None,
    *,
    noise: npt.NDArray[np.float64] | None = None,
    pose_weights: npt.NDArray[np.float64] | None = None,
) -> tuple[dict[str, Any], float]:
    """Adam on the noise-weighted squared residual plus weight decay, full batch (seeded batches of
    :data:`MLP_BATCH_ROWS` rows beyond that many). Returns params, final loss (of the last batch).

    structured: x (m, n, F) the chains' features, jac (m, 3, n) their joint-offset columns, prior (n, F);
    pose: x (m, 3). target: (m, 3) pose residuals [mm, mm, rad]. noise: (3,) σ per DOF the loss is
    weighted by [mm, mm, rad] (default: :func:`noise_weights`'s); pose_weights: (m,) a weight per
    pose on its squared residual (the re-identification's Huber weights: a slip it down-weighted is
    down-weighted here too; default all 1). ``cfg.epochs`` 0: the initial (zero read-out) parameters.
    Several structured fits of one shape at once: :func:`fit_ensembles`."""
    with training_torch() as torch:
        torch.manual_seed(cfg.seed)
        n_chains = x.shape[1] if kind == "structured" else 0
        params = initial_params(kind, cfg.ensemble, x.shape[-1], cfg.hidden, cfg.seed, n_chains)
        for p in params.values():
            p.requires_grad_(True)
        fixed = {} if prior is None else {"prior": torch.tensor(prior)}
        w = torch.tensor(noise_weights() if noise is None else 1.0 / np.asarray(noise, dtype=np.float64))
        xt = torch.tensor(x)
        rt = torch.tensor(target) * w  # (n, 3)
        pw = torch.ones(x.shape[0], dtype=torch.float64) if pose_weights is None else torch.tensor(pose_weights)
        jt = None if jac is None else torch.tensor(jac) * w[None, :, None] * EPS_SCALE_RAD  # (m, 3, n)
        out_scale = torch.tensor(POSE_OUT_SCALE) * w
        n = x.shape[0]
        decayed = decay_terms(params)
        every = {**params, **fixed}  # the same tensors: Adam updates them in place

        def data_loss(rows=None):
            """The ensemble's summed, pose-weighted mean squared residual in noise units (a tensor), over
            ``rows`` (a tensor of row indices) or every row."""
            if rows is None:
                xb, jb, rb, wb, nb = xt, jt, rt, pw, n
            else:
                xb, rb, wb, nb = xt[rows], rt[rows], pw[rows], len(rows)
                jb = None if jt is None else jt[rows]
            y = ensemble_forward(kind, every, xb)
            pred = torch.einsum("nic,enc->eni", jb, y) if kind == "structured" else y * out_scale
            return (((pred - rb[None]) ** 2) * wb[None, :, None]).sum() / (nb * 3)

        # up to MLP_BATCH_ROWS rows each step is the full batch; a larger campaign draws a seeded batch of
        # that many per step, so a step's cost is bounded and the same loss is estimated without bias
        batches = None if n <= MLP_BATCH_ROWS else torch.Generator().manual_seed(int(cfg.seed) * 1000 + 999)

        def step_loss():
            batch = None if batches is None else torch.randint(n, (MLP_BATCH_ROWS,), generator=batches)
            data = data_loss(batch)
            reg = sum((p**2).sum() for p in decayed)
            return data + cfg.weight_decay * reg / cfg.ensemble, data

        loss_v = float(adam_steps(params, step_loss, cfg, f"train {kind}"))
        if cfg.epochs == 0:
            with torch.no_grad():
                if n <= MLP_BATCH_ROWS:
                    loss_v = float(data_loss()) / cfg.ensemble
                else:  # block by block: the whole campaign's activations at once would be (E, m, n, hidden)
                    blocks = torch.arange(n).split(MLP_BATCH_ROWS)
                    loss_v = sum(float(data_loss(b)) * len(b) for b in blocks) / n / cfg.ensemble
        out = {k: p.detach().clone().contiguous() for k, p in params.items()}
        out.update({k: v.clone().contiguous() for k, v in fixed.items()})
        return out, loss_v


def data_hash(alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64]) -> str:
    """SHA-256 of the training data (commands and measured poses, float64 bytes)."""
    h = hashlib.sha256()
    for a in (alpha_cmd, measured):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def expected_shapes(variant: str, members: int, hidden: int, width: int, n_chains: int) -> dict[str, list[int]]:
    """Parameter shapes of an ensemble (see :func:`initial_params`); ``width`` the input features,
    ``n_chains`` the robot's chains (one network each in the structured variant)."""
    chains = [n_chains] if variant == "structured" else []
    out = 1 if variant == "structured" else 3
    shapes = {
        "w1": [members, *chains, width, hidden],
        "b1": [members, *chains, hidden],
        "w2": [members, *chains, hidden, out],
        "b2": [members, *chains, out],
        "lin": [members, *chains, width, out],
    }
    if variant == "structured":
        shapes["prior"] = [n_chains, width]
    return shapes
