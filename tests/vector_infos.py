"""Vector infos compared row by row: what the vector env must keep equal to its references (N single
envs, or one process for the sharded env). Shared by the vector-env tests.

The batched solve takes another floating-point path than one robot's, so the floats agree to the
equilibrium solver's tolerance, ``FORWARD_TOL_MM``; the integers and object entries exactly.
"""

from __future__ import annotations

import numpy as np

POSE_TOL_MM = 1e-9  # FORWARD_TOL_MM
# per info entry, the tolerance its unit and the pose tolerance give (torques: 5,000 N·m/rad times ~1e-11 rad)
TOL = {"servo_torques_Nm": 1e-6, "preload_torque_Nm": 1e-6, "measured_error_phi_deg": 1e-9, "true_error_phi_deg": 1e-9}
REWARD_TOL = 1e-8  # error / 0.1 mm, the error within 1e-9 mm


def same_infos(a: dict, b: dict, where: str) -> None:
    """Assert two vector infos equal: the same keys, integers and object entries exact, floats within
    ``TOL`` (default ``POSE_TOL_MM``); nested dicts (``final_info``) alike."""
    assert set(a) == set(b), f"{where}: keys differ: {set(a) ^ set(b)}"
    for key, x in a.items():
        y = b[key]
        if isinstance(x, dict):
            same_infos(x, y, f"{where}/{key}")
        elif x.dtype == object:
            assert all((p is None and q is None) or np.array_equal(p, q) for p, q in zip(x, y, strict=True)), key
        else:
            assert x.dtype == y.dtype and x.shape == y.shape, (where, key, x.dtype, y.dtype, x.shape, y.shape)
            if x.dtype.kind in "biu":
                assert np.array_equal(x, y), (where, key)
            else:
                np.testing.assert_allclose(x, y, rtol=0, atol=TOL.get(key, POSE_TOL_MM), err_msg=f"{where}: {key}")
