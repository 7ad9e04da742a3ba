"""The env read through a lab's instrument (``instrument=``, SPEC §12): the simulator stands the
instrument in a drawn setup (``instrument_setup_seed``: metres away at any angle, its points mm off
their mounts; the paper's tracker stays the base-frame tracker of today), the cell reads with it, and
the reward is what the instrument reads at the tool point (its point 1) against the target's place
in its frame. The observation keeps the base-frame targets the env asks for."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation.framed import FramedCompensator
from fourrrr.evaluation.instrument_study import AtTruePlace
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument, load_instrument
from fourrrr.measure.setup import InstrumentSetup, SimulatedInstrument, simulated_setup

FloatArray = npt.NDArray[np.float64]


class InstrumentView:
    """The instrument an env reads with, in its true (simulated) setup."""

    def __init__(self, instrument: Instrument, setup_seed: int):
        self.instrument = instrument
        self.setup: InstrumentSetup = simulated_setup(instrument, setup_seed)

    @property
    def reads_orientation(self) -> bool:
        return self.instrument.n_points >= 2

    def tracker(self) -> SimulatedInstrument:
        """The cell's reader (``SimulatedCell`` reseeds it with the cell)."""
        return SimulatedInstrument(self.setup, seed=0)

    def targets(self, base_targets: npt.ArrayLike) -> FloatArray:
        """The instrument-frame tool targets (m, 3) of base-frame platform targets (m, 3) [mm, mm, rad]."""
        return self.setup.tool_points(np.atleast_2d(np.asarray(base_targets, dtype=np.float64)))

    def commands_for(self, compensator: Any, base_targets: FloatArray) -> Any:
        """A framed compensator (calibrated with this instrument) is given the targets in its frame."""
        if isinstance(compensator, FramedCompensator):
            return AtTruePlace(compensator, self.setup).command(base_targets)
        return compensator.command(base_targets)


def instrument_view(instrument: Instrument | str | os.PathLike | None, setup_seed: Any) -> InstrumentView | None:
    """The ``instrument`` / ``instrument_setup_seed`` options resolved (None: the paper's tracker, as ever)."""
    if isinstance(setup_seed, bool) or not isinstance(setup_seed, (int, np.integer)) or setup_seed < 0:
        raise TypeError(f"instrument_setup_seed: expected an integer >= 0, got {setup_seed!r}")
    if instrument is None:
        return None
    inst = load_instrument(instrument)
    if inst == DEFAULT_INSTRUMENT:
        return None
    return InstrumentView(inst, int(setup_seed))
