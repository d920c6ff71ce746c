"""One step of the whole pipeline per synchronised frame, with stage timings (open-loop replay).

extractor -> Kalman -> features -> ``J`` and servo law -> NMPC, exactly as the UAV ran it,
but fed from a log: the odometry gives the Kalman input twist and the NMPC's initial state,
and nothing the pipeline computes acts back on the recorded flight. ``step`` never raises
on a frame: whatever is missing or broken becomes the row's ``status`` (DESIGN "Bad
input"), and every input frame gives exactly one ``FrameResult``, which is one row of
``frames.csv``.

Status of a frame, first match wins (all that apply are kept in ``flags``):
``decode_error`` (no color image), ``time_backwards``, ``nan_odom`` and ``no_odom``
(extractor and features only, no controller), ``no_lines`` (fewer than two valid lines:
the reference commands zero), ``solver_fail`` (the NMPC applied its shifted previous
solution), ``no_depth`` (RGB branch only, still controls), ``ok``. ``error`` is kept for
a pvreplay bug caught on one frame, so one bad frame cannot end a long replay.

When the depth for ``J_f`` or the height over the array cannot be had on a frame, the last
value is used (``depth_src`` / ``height_src`` say so); before any value exists the height
comes from odometry when it can, else it is taken as the desired height (no vertical
command), and the depth is the camera's distance implied by that height.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.pipeline.extract import Extraction, make_extractor
from pvreplay.pipeline.features import (
    CentreLine,
    LineFeatures,
    depth_along_centre_line,
    features_from_lines,
    height_over_array,
    task_jacobian,
)
from pvreplay.pipeline.kalman import (
    LinearModel,
    TwinLineFilter,
    filter_noise,
    model_for_interval,
    rotated_twist,
    twist_in_model_frame,
)
from pvreplay.pipeline.kalman_interaction import InteractionTwinFilter, interaction_noise
from pvreplay.pipeline.lines import Line
from pvreplay.pipeline.rate import ServoHold, Ticker
from pvreplay.pipeline.servo import servo_law
from pvreplay.pipeline.servo_authors import authors_error, authors_jacobian, authors_servo_law
from pvreplay.pipeline.servo_realised import task_for_realised_vz
from pvreplay.records import CameraIntrinsics, Frame

log = logging.getLogger(__name__)

NAN = math.nan

#: Every status a row can have, in priority order (the first that applies is the status).
STATUSES: tuple[str, ...] = (
    "decode_error",
    "time_backwards",
    "nan_odom",
    "no_odom",
    "no_lines",
    "solver_fail",
    "no_depth",
    "ok",
    "error",
)

#: Statuses whose NMPC output is the frame's control (the ``u_{-1}`` of the next frame's rate cost).
_CONTROLLED = frozenset({"ok", "no_depth"})

#: Stage timing columns, in pipeline order (``t_total_ms`` is the step without decoding).
STAGES: tuple[str, ...] = ("decode", "extract", "kalman", "servo", "nmpc", "total")


@dataclass(frozen=True, slots=True)
class FrameResult:
    """One row of ``frames.csv``: the DESIGN columns in order, then pvreplay's extras.

    Lines are ``(vx, vy, x0, y0)`` in absolute pixels (``l_``/``r_`` as fitted, ``lf_``/``rf_``
    filtered); ``u1 v1 u2 v2`` are ``zeta1``/``zeta2`` in centred pixels; ``tw_*`` is the twist
    fed to the Kalman model in its input frame; ``nu_c_*`` the servo command (body frame),
    ``nu_ref_*`` the NMPC's first control. NaN means "not computed on this frame".
    """

    t_ns: int
    frame: int
    status: str
    l_vx: float = NAN
    l_vy: float = NAN
    l_x0: float = NAN
    l_y0: float = NAN
    r_vx: float = NAN
    r_vy: float = NAN
    r_x0: float = NAN
    r_y0: float = NAN
    lf_vx: float = NAN
    lf_vy: float = NAN
    lf_x0: float = NAN
    lf_y0: float = NAN
    rf_vx: float = NAN
    rf_vy: float = NAN
    rf_x0: float = NAN
    rf_y0: float = NAN
    u1: float = NAN
    v1: float = NAN
    u2: float = NAN
    v2: float = NAN
    r_px: float = NAN
    theta_rad: float = NAN
    err_r: float = NAN
    err_theta: float = NAN
    depth_m: float = NAN
    eta_z: float = NAN
    x: float = NAN
    y: float = NAN
    z: float = NAN
    psi: float = NAN
    u: float = NAN
    v: float = NAN
    w: float = NAN
    wz: float = NAN
    tw_vx: float = NAN
    tw_vy: float = NAN
    tw_vz: float = NAN
    tw_wx: float = NAN
    tw_wy: float = NAN
    tw_wz: float = NAN
    nu_c_vx: float = NAN
    nu_c_vy: float = NAN
    nu_c_vz: float = NAN
    nu_c_wx: float = NAN
    nu_c_wy: float = NAN
    nu_c_wz: float = NAN
    nu_d_vx: float = NAN
    nu_d_vz: float = NAN
    nu_ref_u: float = NAN
    nu_ref_v: float = NAN
    nu_ref_w: float = NAN
    nu_ref_r: float = NAN
    nmpc_status: str = ""
    nmpc_iters: int = 0
    t_decode_ms: float = NAN
    t_extract_ms: float = NAN
    t_kalman_ms: float = NAN
    t_servo_ms: float = NAN
    t_nmpc_ms: float = NAN
    t_total_ms: float = NAN
    # --- extras beyond DESIGN's minimum ---
    err_vx: float = NAN
    flags: str = ""
    depth_src: str = ""
    height_src: str = ""
    ground_mm: float = NAN
    p_f: float = NAN
    nmpc_cost: float = NAN
    nmpc_z_max: float = NAN
    nmpc_max_violation: float = NAN
    cmd_vx: float = NAN
    cmd_vy: float = NAN
    cmd_vz: float = NAN
    cmd_wx: float = NAN
    cmd_wy: float = NAN
    cmd_wz: float = NAN

    def values(self) -> list[Any]:
        """The row in ``COLUMNS`` order."""
        return [getattr(self, name) for name in COLUMNS]


COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(FrameResult))
#: The logged-command columns, written only when the log has a command topic.
CMD_COLUMNS: tuple[str, ...] = ("cmd_vx", "cmd_vy", "cmd_vz", "cmd_wx", "cmd_wy", "cmd_wz")


@dataclass(frozen=True, slots=True, eq=False)
class StepDetail:
    """What the annotated output draws, beyond the flat row (the masks and points are views)."""

    image: np.ndarray | None
    extraction: Extraction | None
    left_filtered: Line | None
    right_filtered: Line | None
    features: LineFeatures | None
    camera: CameraIntrinsics | None


@dataclass(frozen=True, slots=True, eq=False)
class Extracted:
    """The extractor stage on one frame: what every pipeline with the same extract settings shares.

    ``ReplayPipeline.extract`` makes it and ``step_detailed`` consumes it, so a sweep can run the
    extractor once per frame and feed several pipelines that differ only downstream of it;
    ``error`` is an exception the extractor raised, re-raised inside each consuming step so
    every pipeline gets the same ``error`` row a lone ``step`` would.
    """

    extraction: Extraction | None
    depth: np.ndarray | None
    decoded: bool
    flags: tuple[str, ...]
    ns: int
    error: Exception | None = None


_LINE_SUFFIXES = {p: tuple(f"{p}_{k}" for k in ("vx", "vy", "x0", "y0")) for p in ("l", "r", "lf", "rf")}
TWIST_COLUMNS = ("tw_vx", "tw_vy", "tw_vz", "tw_wx", "tw_wy", "tw_wz")
NU_C_COLUMNS = ("nu_c_vx", "nu_c_vy", "nu_c_vz", "nu_c_wx", "nu_c_wy", "nu_c_wz")


def _line_cols(prefix: str, line: Line | None) -> dict[str, float]:
    if line is None:
        return {}
    return {
        f"{prefix}_vx": line.vx,
        f"{prefix}_vy": line.vy,
        f"{prefix}_x0": line.x0,
        f"{prefix}_y0": line.y0,
    }


def _ms(t0: int, t1: int) -> float:
    return (t1 - t0) / 1e6


class ReplayPipeline:
    """The paper's pipeline as one object with state across frames (filters, NMPC warm start, fallbacks).

    Args:
        config: the run's ``pvreplay.config.Config``.
        camera: intrinsics when a frame carries none (the preset); a frame's own win.
        model: the Kalman model (None: resolved from ``config.kalman.model``).
        solver: an NMPC solver object (None: built from ``config.nmpc``), for tests and benchmarks.
        frame_dt: the log's frame interval (s); a model more than 10 % off it is converted to
            it with a warning (``kalman.model_for_interval``); None: not checked.
        log_name: the log replayed, named in that warning (with ``--workers`` each log warns).
    """

    def __init__(
        self,
        config: Any,
        camera: CameraIntrinsics | None = None,
        *,
        model: LinearModel | None = None,
        solver: Any = None,
        frame_dt: float | None = None,
        log_name: str | None = None,
    ) -> None:
        from pvreplay.pipeline.nmpc import NMPC_SOLVERS

        self.config = config
        self.camera = camera if camera is not None else config.camera.intrinsics()
        self.ext = config.camera.extrinsics()
        self.extractor = make_extractor(config.extract.impl, config.extract.params())
        self.model = model if model is not None else resolve_model(config.kalman.model)
        self.model, dt_warning = model_for_interval(self.model, frame_dt)
        if dt_warning is not None:  # named by its log (``log_name``) when one is replayed
            log.warning("%s", dt_warning if log_name is None else f"{log_name}: {dt_warning}")
        k = config.kalman
        self.prediction: str = getattr(k, "prediction", "dmd")
        noise = interaction_noise if self.prediction == "interaction" else filter_noise
        Q, R, self.noise_source = noise(
            self.model,
            k.noise,
            None if k.Q is None else np.diag(k.Q),
            None if k.R is None else np.diag(k.R),
        )
        self.filters = TwinLineFilter(self.model, Q=Q, R=R, P0=np.diag(k.P0), max_coast=k.max_coast)
        # kalman.prediction = interaction: the camera-motion EKF, fed the depth of the last frame
        self.motion_filters: InteractionTwinFilter | None = None
        if self.prediction == "interaction":
            self.motion_filters = InteractionTwinFilter(Q, R, np.diag(k.P0), max_coast=k.max_coast)
        self._pred_depth: float | None = None
        self.servo = config.servo.params()
        self.xi_d_dot = np.array(config.servo.xi_d_dot, dtype=np.float64)
        self.vz_feedback = config.servo.vz_feedback == "measured"
        self.nmpc = solver if solver is not None else NMPC_SOLVERS[config.nmpc.solver](config.nmpc.params())
        self._last_depth: float | None = None
        self._last_height: float | None = None
        self._nmpc_t_ns: int | None = None  # stamp of the last NMPC call (its warm-start shift)
        # The authors' code beside the paper (docs/authors-code.md): each option, paper by default.
        s, n = config.servo, config.nmpc
        self.authors_law = s.law == "authors"
        self.authors_jacobian = s.jacobian == "authors"
        self.twist_rotation = config.kalman.twist_rotation
        self.authors_nmpc = n.formulation == "authors"
        self.ref_scale = float(n.ref_scale)
        idle: tuple[np.ndarray, np.ndarray] = (np.zeros(6), np.full(6, NAN))
        self._servo_hold = ServoHold(s.rate_hz, idle) if s.rate_hz > 0.0 else None
        self._nmpc_ticker = Ticker(n.rate_hz) if n.rate_hz > 0.0 else None
        self._nmpc_period_s = 0.0 if n.rate_hz <= 0.0 else 1.0 / n.rate_hz
        self._nmpc_last: Any = None  # the last NMPC result, held between its ticks

    # -- public ------------------------------------------------------------------------

    def step(self, frame: Frame, decode_ns: int | None = None) -> FrameResult:
        """Run the pipeline on one frame; ``decode_ns`` is the reader's time to produce it."""
        return self.step_detailed(frame, decode_ns)[0]

    def step_detailed(
        self, frame: Frame, decode_ns: int | None = None, extracted: Extracted | None = None
    ) -> tuple[FrameResult, StepDetail]:
        """``step`` plus what the annotated MCAP draws; ``extracted``: the frame's shared extraction."""
        t0 = time.perf_counter_ns()
        try:
            shared = extracted is not None
            pre = extracted if extracted is not None else self.extract(frame)
            if pre.error is not None:
                raise pre.error
            return self._step(frame, decode_ns, t0, pre, shared)
        except Exception as exc:  # a pvreplay bug on one frame must not end the replay
            log.warning("frame %d: internal error %s: %s", frame.index, type(exc).__name__, exc)
            self.nmpc.forget_input()
            row = FrameResult(
                t_ns=frame.t_ns,
                frame=frame.index,
                status="error",
                flags=f"error:{type(exc).__name__}",
                t_decode_ms=NAN if decode_ns is None else decode_ns / 1e6,
                t_total_ms=_ms(t0, time.perf_counter_ns()),
            )
            return row, StepDetail(None, None, None, None, None, frame.camera or self.camera)

    def extract(self, frame: Frame) -> Extracted:
        """Stage 1 alone (Algorithm 3); never raises (an internal error is kept in ``error``)."""
        t = time.perf_counter_ns()
        try:
            decoded = _is_decoded(frame)
            depth_img = frame.depth.depth_mm if frame.depth is not None else None
            extraction: Extraction | None = None
            flags: list[str] = []
            if decoded and frame.color is not None:
                extraction, depth_img, problem = self._extract(frame.color.image, depth_img, flags)
                if extraction is None:  # the decoded color is not an image the extractor can read
                    decoded = False
                    flags.append(f"decode_error:{problem}")
        except Exception as exc:  # the consuming step turns it into the frame's error row
            return Extracted(None, None, False, (), time.perf_counter_ns() - t, exc)
        return Extracted(extraction, depth_img, decoded, tuple(flags), time.perf_counter_ns() - t)

    # -- the step ------------------------------------------------------------------------

    def _step(
        self, frame: Frame, decode_ns: int | None, t0: int, pre: Extracted, shared: bool
    ) -> tuple[FrameResult, StepDetail]:
        intr = frame.camera if frame.camera is not None else self.camera
        flags: list[str] = []
        out: dict[str, Any] = {}
        for issue in frame.issues:  # reader tags: keep the reason text of decode problems
            tag = issue.split(":", 1)[0]
            if tag in ("decode_error", "depth_decode_error", "time_backwards", "nan_odom"):
                flags.append(issue)
        if not _is_decoded(frame) and frame.color is None and not frame.issues:
            flags.append("decode_error")

        # odometry: state and the Kalman input twist
        odom = frame.odom
        odom_ok = odom is not None and odom.finite
        if odom is None:
            flags.append("no_odom")
        elif not odom.finite:
            flags.append("nan_odom")
        if odom is not None:
            out.update(x=odom.x, y=odom.y, z=odom.z, psi=odom.yaw, u=odom.u, v=odom.v, w=odom.w, wz=odom.r)
        if frame.cmd is not None:
            c = frame.cmd
            out.update(cmd_vx=c.vx, cmd_vy=c.vy, cmd_vz=c.vz, cmd_wx=c.wx, cmd_wy=c.wy, cmd_wz=c.wz)

        # 1. extractor (run by ``extract``, here or once for several pipelines)
        extraction, depth_img, decoded = pre.extraction, pre.depth, pre.decoded
        flags.extend(pre.flags)
        if depth_img is None:
            flags.append("no_depth")
        if extraction is not None:
            out.update(_line_cols("l", extraction.left_fit), **_line_cols("r", extraction.right_fit))
            out["ground_mm"] = NAN if extraction.ground_mm is None else float(extraction.ground_mm)
        lines_ok = extraction is not None and extraction.ok
        if decoded and not lines_ok:
            flags.append("no_lines")

        # 2. Kalman filter, input twist in the model's frame
        t2 = time.perf_counter_ns()
        t1 = t2 - pre.ns  # the extractor's time, as if it had run here
        twist = nu_camera = None
        if odom_ok and odom is not None:
            nu_body = np.array([odom.u, odom.v, odom.w, odom.p, odom.q, odom.r])
            if self.twist_rotation != "body":
                nu_body = rotated_twist(nu_body, odom.yaw, odom.twist_frame_in, self.twist_rotation)
            twist = twist_in_model_frame(nu_body, self.model, self.ext)
            if self.motion_filters is not None:  # the camera's own motion, whatever the model's frame
                nu_camera = twist if self.model.input_frame == "camera" else self.ext.T_inv @ nu_body
            out.update(
                zip(("tw_vx", "tw_vy", "tw_vz", "tw_wx", "tw_wy", "tw_wz"), twist.tolist(), strict=True)
            )
        meas_l = extraction.left if lines_ok and extraction is not None else None
        meas_r = extraction.right if lines_ok and extraction is not None else None
        if self.motion_filters is None:
            left_f, right_f = self.filters.step(meas_l, meas_r, twist)
        else:
            left_f, right_f = self.motion_filters.step(
                meas_l, meas_r, nu_camera, frame.t_ns, self._pred_depth, intr
            )
        out.update(_line_cols("lf", left_f), **_line_cols("rf", right_f))

        # 3-6. features, depth and height, J and the servo law
        t3 = time.perf_counter_ns()
        feats: LineFeatures | None = None
        if lines_ok and left_f is not None and right_f is not None:
            feats = self._features(left_f, right_f, intr)
            if feats is None:
                flags.append("no_lines")
        nu_c4: np.ndarray | None = None
        x0: np.ndarray | None = None
        if feats is not None:
            z1, z2 = feats.zeta1, feats.zeta2
            out.update(
                u1=z1[0], v1=z1[1], u2=z2[0], v2=z2[1], r_px=feats.r, theta_rad=feats.theta,
                err_r=feats.xi_tilde[0], err_theta=feats.xi_tilde[1], p_f=feats.p_f,
            )  # fmt: skip
        measured = None
        if feats is not None and depth_img is not None and extraction is not None:
            measured = depth_along_centre_line(
                depth_img, feats.centre, panel_upper_mm=extraction.panel_upper_mm
            )
        eta_z, height_src = self._height(measured, odom.z if odom_ok and odom is not None else None)
        depth_m, depth_src = self._depth(measured, eta_z)
        out.update(eta_z=eta_z, depth_m=depth_m, depth_src=depth_src, height_src=height_src)
        if self.motion_filters is not None:  # the depth the next prediction back-projects at
            self._pred_depth = self._prediction_depth(measured, eta_z)
        controls = odom_ok and decoded
        nmpc_ticks = 1 if self._nmpc_ticker is None else self._nmpc_ticker.ticks(frame.t_ns)
        if controls:
            if feats is not None:
                J, xi = self._task(feats, depth_m, intr)
                if self.authors_law:
                    d_des = self._d_desired(intr)
                    so = authors_servo_law(J, xi, feats.centre.d_l1l2_px, d_des, self.servo, self.xi_d_dot)
                else:
                    so = servo_law(J, xi, eta_z, self.servo, self.xi_d_dot)
                if so.singular:
                    flags.append("singular")
                nu_c = so.nu_c
                nu_d = so.nu_d
                if self.vz_feedback and odom is not None and not so.singular:
                    nu_c = task_for_realised_vz(nu_c, J, so.J_dag, odom.w, self.servo)
            else:  # no lines: the reference commands zero (DESIGN step 1)
                nu_c = np.zeros(6)
                nu_d = np.full(6, NAN)
            if self._servo_hold is not None:  # the command published at the servo's own rate
                nu_c, nu_d = self._servo_hold.step(frame.t_ns, (nu_c, nu_d))
            c = nu_c.tolist()  # plain floats: indexing the array costs a scalar object each
            out.update(
                zip(("nu_c_vx", "nu_c_vy", "nu_c_vz", "nu_c_wx", "nu_c_wy", "nu_c_wz"), c, strict=True)
            )
            out.update(nu_d_vx=float(nu_d[0]), nu_d_vz=float(nu_d[2]))
            if odom is not None:
                out["err_vx"] = c[0] - odom.u
                x0 = odom.state8()
                if not self.authors_nmpc:  # theirs: the odometry's z (nmpc_authors)
                    x0[2] = eta_z
            nu_c4 = np.array((c[0], c[1], c[2], c[5]))
            if self.ref_scale != 1.0:  # xref[4:8] = 1.575 * hdp_vision (S_UAV_simple_acados.py:586-590)
                nu_c4 = self.ref_scale * nu_c4
        elif self._servo_hold is not None:  # no callback on this frame; the ticks still count
            self._servo_hold.step(frame.t_ns, None)

        # 7. NMPC from the odometry state (z = height over the array) towards nu_c
        t4 = time.perf_counter_ns()
        if x0 is not None and nu_c4 is not None:
            res, iters, fresh = self._nmpc(x0, nu_c4, frame.t_ns, nmpc_ticks)
            out.update(
                nu_ref_u=float(res.u0[0]), nu_ref_v=float(res.u0[1]), nu_ref_w=float(res.u0[2]),
                nu_ref_r=float(res.u0[3]), nmpc_status=res.status, nmpc_iters=iters,
                nmpc_cost=float(res.cost),
            )  # fmt: skip
            zs = res.x_pred[1:, 2].tolist()  # plain floats: two numpy reductions cost more here
            out["nmpc_z_max"] = max(zs) if math.isfinite(sum(zs)) else NAN
            out["nmpc_max_violation"] = float(res.max_violation)
            if res.status != "ok" and fresh:
                flags.append("solver_fail")
        t5 = time.perf_counter_ns()

        tags = {f.split(":", 1)[0] for f in flags}
        status = next((s for s in STATUSES if s in tags), "ok")
        if status not in _CONTROLLED:
            # No NMPC control on this frame: the next call's u_{-1} (rate cost) is the
            # input that holds the measured velocity, not a stale or unused output.
            self.nmpc.forget_input()
        row = FrameResult(
            t_ns=frame.t_ns,
            frame=frame.index,
            status=status,
            flags="|".join(dict.fromkeys(f.replace("|", "/") for f in flags)),
            t_decode_ms=NAN if decode_ns is None else decode_ns / 1e6,
            t_extract_ms=_ms(t1, t2) if extraction is not None else NAN,
            t_kalman_ms=_ms(t2, t3),
            t_servo_ms=_ms(t3, t4) if controls or feats is not None else NAN,
            t_nmpc_ms=_ms(t4, t5) if x0 is not None else NAN,
            t_total_ms=_ms(t0 - (pre.ns if shared else 0), t5),
            **out,
        )
        image = frame.color.image if decoded and frame.color is not None else None
        return row, StepDetail(image, extraction, left_f, right_f, feats, intr)

    # -- helpers ---------------------------------------------------------------------------

    def _task(self, feats: LineFeatures, depth_m: float, intr: CameraIntrinsics) -> tuple[np.ndarray, Any]:
        """The task Jacobian and error: DESIGN step 5, or the authors' ``J_sal`` (``servo.jacobian``)."""
        if not self.authors_jacobian:
            return task_jacobian(feats.zeta1, feats.zeta2, depth_m, intr, self.ext), feats.xi_tilde
        f = self.config.features
        J = authors_jacobian(
            feats.zeta1, feats.zeta2, depth_m, intr.fx, intr.fy, self.ext.R_bc, self.ext.t_bc
        )
        return J, authors_error(feats.zeta1, feats.zeta2, intr.width, r_d=f.r_d, theta_d=f.theta_d)

    def _d_desired(self, intr: CameraIntrinsics) -> float:
        """Their ``d_panel_d`` (px): ``features.d_desired_px``, else the array's width at ``eta_zd``."""
        f = self.config.features
        if f.d_desired_px is not None:
            return float(f.d_desired_px)
        return intr.fx * f.array_width_m / self.servo.eta_zd

    def _nmpc(self, x0: np.ndarray, nu: np.ndarray, t_ns: int, ticks: int) -> tuple[Any, int, bool]:
        """The NMPC's result at this frame, its iterations, and whether it ran now (``nmpc.rate_hz``).

        One call per frame by default. At its own rate, one RTI per tick since the previous
        frame, each from this frame's state (the newest odometry pvreplay has) towards the
        command in effect now; with no tick the last result is held (0 iterations).
        """
        if ticks <= 0 and self._nmpc_last is not None:
            return self._nmpc_last, 0, False
        since = None if self._nmpc_t_ns is None else (t_ns - self._nmpc_t_ns) / 1e9
        res = self.nmpc.solve(x0, nu, dt_since_last=since)
        for _ in range(ticks - 1):  # the further ticks since the previous frame
            res = self.nmpc.solve(x0, nu, dt_since_last=self._nmpc_period_s)
        self._nmpc_t_ns = t_ns
        self._nmpc_last = res
        return res, int(res.iterations) if ticks <= 1 else ticks, True

    def _extract(
        self, image: np.ndarray, depth: np.ndarray | None, flags: list[str]
    ) -> tuple[Extraction | None, np.ndarray | None, str]:
        """Run the extractor; a depth image it rejects (other size) is dropped, not fatal."""
        try:
            return self.extractor(image, depth), depth, ""
        except InputError as exc:
            if depth is None:
                return None, None, exc.message
            flags.append(f"depth_unusable:{exc.message}")
        try:
            return self.extractor(image, None), None, ""
        except InputError as exc:
            return None, None, exc.message

    def _features(self, left: Line, right: Line, intr: CameraIntrinsics) -> LineFeatures | None:
        f = self.config.features
        try:
            feats = features_from_lines(
                left,
                right,
                intr,
                array_width_m=f.array_width_m,
                eta_zd=self.servo.eta_zd,
                d_desired_px=f.d_desired_px,
                r_d=f.r_d,
                theta_d=f.theta_d,
            )
        except ValueError:  # degenerate (horizontal) filtered lines
            return None
        (u1, v1), (u2, v2) = feats.zeta1, feats.zeta2
        # a sum is finite only when every term is (pixels and radians: no overflow to inf)
        if not math.isfinite(u1 + v1 + u2 + v2 + feats.r + feats.theta) or feats.p_f <= 0.0:
            return None
        return feats

    def _height(self, measured_depth: float | None, odom_z: float | None) -> tuple[float, str]:
        """Height over the array per ``features.height_source``, with the DESIGN fallbacks."""
        f = self.config.features
        h = height_over_array(
            f.height_source, depth_m=measured_depth, odom_z=odom_z, array_z_m=f.array_z_m, ext=self.ext
        )
        if h is not None and math.isfinite(h):
            self._last_height = h
            return h, "depth" if f.height_source == "depth" else "odometry"
        if self._last_height is not None:
            return self._last_height, "last"
        if odom_z is not None and math.isfinite(odom_z):
            return odom_z - f.array_z_m, "odometry"
        return self.servo.eta_zd, "desired"

    def _prediction_depth(self, measured: float | None, eta_z: float) -> float | None:
        """The lines' depth for the camera-motion prediction: measured, else implied by the height.

        Unlike ``J_f``'s depth it ignores ``depth_mode = constant`` (1 m would move the lines
        three times too far at 3 m) and never reuses a stale measurement over a fresh height.
        """
        if measured is not None and math.isfinite(measured) and measured > 0.0:
            return measured
        implied = eta_z + float(self.ext.t_bc[2])
        return implied if math.isfinite(implied) and implied > 0.0 else None

    def _depth(self, measured: float | None, eta_z: float) -> tuple[float, str]:
        """Depth ``z`` of ``J_f``: measured (with fallbacks) or the configured constant."""
        f = self.config.features
        if f.depth_mode == "constant":
            return f.depth_constant_m, "constant"
        if measured is not None and math.isfinite(measured) and measured > 0.0:
            self._last_depth = measured
            return measured, "measured"
        if self._last_depth is not None:
            return self._last_depth, "last"
        implied = eta_z + float(self.ext.t_bc[2])
        return (implied, "height") if implied > 0.0 else (f.depth_constant_m, "constant")


def _is_decoded(frame: Frame) -> bool:
    """The frame has a color image the reader decoded (the extractor may still refuse it)."""
    return frame.color is not None and not any(i.startswith("decode_error") for i in frame.issues)


def resolve_model(name: str) -> LinearModel:
    """``default`` (the bundled identified model, else the authors'), ``authors``, or a path."""
    from importlib import resources

    from pvreplay.pipeline.kalman import AUTHORS_MODEL, load_model, model_from_dict

    if name == "authors":
        return AUTHORS_MODEL
    if name == "default":
        bundled = resources.files("pvreplay") / "data" / "default_model.json"
        if bundled.is_file():
            import json

            return model_from_dict(json.loads(bundled.read_text(encoding="utf-8")), str(bundled))
        return AUTHORS_MODEL
    return load_model(name)


def model_source(name: str) -> str:
    """Where ``resolve_model(name)`` takes the model from, for ``summary.json``."""
    from importlib import resources

    if name == "default":
        bundled = resources.files("pvreplay") / "data" / "default_model.json"
        return "default (pvreplay/data/default_model.json)" if bundled.is_file() else "default (authors)"
    return name


__all__ = [
    "CMD_COLUMNS",
    "COLUMNS",
    "STAGES",
    "STATUSES",
    "CentreLine",
    "Extracted",
    "FrameResult",
    "ReplayPipeline",
    "StepDetail",
    "model_source",
    "resolve_model",
]
