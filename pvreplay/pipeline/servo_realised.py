"""The servo's task for the vertical speed the UAV really flies (``servo.vz_feedback``).

Eq. 6 is the solution of ``min ||nu - nu_d||_W`` subject to ``J nu = xi_d_dot + K xi_tilde``
under the paper's assumption of perfect tracking (``nu = nu_c``). Its lateral, forward and
yaw components therefore cancel the effect on the features of the vertical speed ``nu_c,z``
it asks for: climbing shrinks the image towards the principal point (``dr/dt`` has a term
``r vz / Z``), so a climb request comes with a lateral command that holds ``r`` against it.
When the UAV does not fly that vertical speed (the NMPC holds it at the 4.5 m bound while
``k2 tanh(eta_zd - eta_z)`` still asks for several m/s, or the input bound clips it), that
lateral command is a disturbance the task term did not account for, and it grows with
``r``: the array drifts out of the image (paper Fig. 6's experiment).

The fix keeps the paper's optimisation and adds what is known about the vertical speed:
``min ||nu - nu_d||_W`` subject to ``J nu = task`` and ``nu_z = w`` (the measured vertical
speed). Its solution is eq. 6's plus a rank-one correction inside the null space of ``J``,
``nu = nu_c + g (w - nu_c,z) / g_z`` with ``g = (I - J_dag J) W^-1 e_z``, so ``J nu = task``
still holds exactly. Only the other components are replaced: the vertical request stays
eq. 6's, because it is the height loop's command to the NMPC (which bounds it); flying the
measured speed instead would leave nothing that climbs. With ``w = nu_c,z`` (perfect tracking)
the command is eq. 6's exactly.
"""

from __future__ import annotations

import numpy as np

from pvreplay.pipeline.servo import ServoParams

#: Index of ``vz`` in the 6-D twist.
VZ = 2
#: ``g_z`` relative to ``W^-1_zz`` below which the task fixes ``vz`` itself (nothing to correct).
MIN_FREEDOM = 1e-9


def task_for_realised_vz(
    nu_c: np.ndarray, J: np.ndarray, J_dag: np.ndarray, vz: float, params: ServoParams
) -> np.ndarray:
    """``nu_c`` whose components other than ``vz`` realise the task for the vertical speed ``vz``.

    Args:
        nu_c: eq. 6's command (6,).
        J: the task Jacobian (2x6) ``nu_c`` was computed with.
        J_dag: its W-weighted pseudo-inverse (6x2), as ``servo_law`` returned it.
        vz: the vertical speed the UAV flies (m/s, body frame).
        params: the servo's gains (``W``).
    """
    w_inv_z = params.W_inv[:, VZ]
    g = w_inv_z - np.dot(J_dag, np.dot(J, w_inv_z))
    if not g[VZ] > MIN_FREEDOM * w_inv_z[VZ]:
        return nu_c
    out = nu_c + g * ((vz - nu_c[VZ]) / g[VZ])
    out[VZ] = nu_c[VZ]
    return out
