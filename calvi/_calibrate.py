"""Calibration driver: model choice, pinhole bundle adjustment, plane constants, outliers."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ._errors import (
    CalibrationError,
    DegenerateGeometryError,
    ImplausibleFitError,
    TooFewPointsError,
)
from ._geometry import apply_pose
from ._views import View, as_views
from .pinhole import EXTRINSIC_NAMES, INTRINSIC_NAMES, PinholeModel, dlt_pinhole
from .polynomial import fit_polynomial
from .rational import fit_rational

__all__ = ["Calibration", "calibrate", "calibrate_cameras", "estimate_plane_constants", "MODELS"]

#: Model names accepted by :func:`calibrate`.
MODELS = ("pinhole", "polynomial", "soloff", "rational", "pinhole-cylinder")
_POSES = ("known", "estimate")
_FIX_GROUPS = {
    "tangential": ("p1", "p2"),
    "radial": ("k1", "k2", "k3"),
    "distortion": ("k1", "k2", "p1", "p2", "k3"),
    "principal_point": ("cx", "cy"),
    "focal": ("fx", "fy"),
}
PLANE_CONSTANT_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")


@dataclass(frozen=True, eq=False)
class Calibration:
    """Result of :func:`calibrate` for one camera.

    Attributes
    ----------
    model : PinholeModel, PolynomialModel, RationalModel or CylinderModel
        The fitted camera model (``project`` / ``back_project``).
    views : tuple of View
        The input views (world coordinates as given, i.e. nominal when poses are estimated).
    world_xyz : tuple of ndarray
        World coordinates used for each view: the given ones, or with the estimated plane
        constants applied when ``poses="estimate"``.
    residuals : tuple of ndarray, shape (n_v, 2)
        Detected minus reprojected image points (px) for every point of every view.
    inliers : tuple of ndarray of bool, shape (n_v,)
        Points kept by the outlier removal.
    rms : float
        Reprojection RMS over the inliers, ``sqrt(sum |r|² / n)`` (px) as OpenCV reports it.
    view_rms : ndarray, shape (n_views,)
        The same per view.
    parameter_names, parameters, parameter_std : tuple of str, ndarray, ndarray
        Fitted parameters and their standard deviations from the Jacobian
        (``s² (JᵀJ)⁻¹`` with ``s²`` the residual variance); empty for the linear models.
    plane_constants : ndarray, shape (n_views, 6)
        ``(rx, ry, rz, tx, ty, tz)`` per view: the rigid motion ``X' = R X + t`` (rotation
        vector in rad, translation in mm) that moves the given target points to where the
        camera sees them. Estimated a posteriori with the camera fixed when
        ``poses="known"`` (to reveal positioning errors), optimised jointly with the camera
        when ``poses="estimate"`` (view 0 fixes the world frame and has zeros).
    poses : str
        ``"known"`` or ``"estimate"``.
    """

    model: Any
    views: tuple[View, ...]
    world_xyz: tuple[np.ndarray, ...]
    residuals: tuple[np.ndarray, ...]
    inliers: tuple[np.ndarray, ...]
    rms: float
    view_rms: np.ndarray
    parameter_names: tuple[str, ...]
    parameters: np.ndarray
    parameter_std: np.ndarray
    plane_constants: np.ndarray
    poses: str

    def std(self, name: str) -> float:
        """Standard deviation of the parameter ``name`` (e.g. ``"fx"``)."""
        try:
            return float(self.parameter_std[self.parameter_names.index(name)])
        except ValueError:
            raise CalibrationError(
                f"no parameter {name!r}; fitted parameters are {', '.join(self.parameter_names)}"
            ) from None


def _rms(residuals: Sequence[np.ndarray], masks: Sequence[np.ndarray]) -> float:
    sq = sum(float(np.sum(r[m] ** 2)) for r, m in zip(residuals, masks, strict=True))
    n = sum(int(np.sum(m)) for m in masks)
    return float(np.sqrt(sq / n)) if n else float("nan")


# --------------------------------------------------------------------------------------
# Pinhole-family bundle adjustment (several cameras, optional per-view plane constants)
# --------------------------------------------------------------------------------------
@dataclass
class CameraSpec:
    """How the optimiser sees one camera: start vector, free mask, names and a builder."""

    x0: np.ndarray
    free: np.ndarray
    names: tuple[str, ...]
    build: Callable[[np.ndarray], Any]


def _fix_mask(fix: Iterable[str], names: Sequence[str]) -> np.ndarray:
    expanded: set[str] = set()
    for f in fix:
        group = _FIX_GROUPS.get(f, (f,))
        for g in group:
            if g not in names:
                raise CalibrationError(
                    f"fix: unknown parameter {f!r}; allowed are {', '.join(names)} and the "
                    f"groups {', '.join(_FIX_GROUPS)}."
                )
            expanded.add(g)
    return np.array([n not in expanded for n in names])


def pinhole_spec(
    start: PinholeModel, fix: Iterable[str], image_size: tuple[int, int] | None
) -> CameraSpec:
    names = INTRINSIC_NAMES + EXTRINSIC_NAMES
    return CameraSpec(
        start.vector,
        _fix_mask(fix, names),
        names,
        lambda v: PinholeModel.from_vector(v, image_size),
    )


def _bundle(
    specs: Sequence[CameraSpec],
    observations: Sequence[Sequence[View | None]],
    masks: Sequence[Sequence[np.ndarray | None]],
    n_views: int,
    estimate_poses: bool,
    start_poses: np.ndarray | None = None,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """Minimise the reprojection error over all cameras and views.

    Returns the camera vectors, the plane constants (n_views, 6), the final Jacobian of the
    free parameters and the free-parameter vector.
    """
    free_idx = []
    offset = 0
    for s in specs:
        free_idx.append(np.flatnonzero(s.free) + offset)
        offset += len(s.x0)
    full0 = np.concatenate([s.x0 for s in specs])
    poses0 = np.zeros((n_views, 6)) if start_poses is None else np.array(start_poses, float)
    free_cam = np.concatenate(free_idx)
    pose_free = n_views - 1 if estimate_poses else 0
    p0 = np.concatenate((full0[free_cam], poses0[1:].ravel() if estimate_poses else []))
    n_obs = sum(int(np.sum(m)) for row in masks for m in row if m is not None)
    if 2 * n_obs < len(p0):
        raise TooFewPointsError(
            f"{len(p0)} parameters to fit from {n_obs} points ({2 * n_obs} coordinates); add "
            "points or views, or fix parameters."
        )

    def unpack(p: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        full = full0.copy()
        full[free_cam] = p[: len(free_cam)]
        poses = poses0.copy()
        if estimate_poses:
            poses[1:] = p[len(free_cam) :].reshape(pose_free, 6)
        vecs, o = [], 0
        for s in specs:
            vecs.append(full[o : o + len(s.x0)])
            o += len(s.x0)
        return vecs, poses

    def residual(p: np.ndarray) -> np.ndarray:
        vecs, poses = unpack(p)
        out = []
        for s, vec, obs_row, mask_row in zip(specs, vecs, observations, masks, strict=True):
            model = s.build(vec)
            for v, (view, m) in enumerate(zip(obs_row, mask_row, strict=True)):
                if view is None or m is None or not np.any(m):
                    continue
                w = view.world_xyz[m]
                if estimate_poses and v > 0:
                    w = apply_pose(poses[v], w)
                uv = view.image_xy[m]
                if isinstance(model, PinholeModel):
                    out.append((model.project(w) - uv).ravel())
                else:  # iterative projection: start Newton at the detected points
                    out.append((model.project(w, start=uv) - uv).ravel())
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, 1e3)

    # Levenberg-Marquardt (MINPACK) with a forward-difference Jacobian, scaled by the
    # Jacobian's column norms (focal lengths ~1e3, k3 ~1e-2 live together in the vector)
    result = least_squares(
        residual, p0, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12,
        max_nfev=200 * (len(p0) + 1),
    )
    vecs, poses = unpack(result.x)
    return vecs, poses, np.asarray(result.jac), result.fun


def _std_from_jacobian(
    jac: np.ndarray, fun: np.ndarray, names: Sequence[str] = (), check: bool = True
) -> np.ndarray:
    """Parameter std from the covariance ``s² (JᵀJ)⁻¹``, ``s²`` the residual variance
    ``|r|² / (n_obs - n_par)``. The Jacobian's columns are scaled to unit norm first; a
    condition number above 1e10 means some combination of parameters is not determined by
    the data (rank deficiency): refused, naming the parameters involved."""
    dof = max(len(fun) - jac.shape[1], 1)
    s2 = float(fun @ fun) / dof
    norms = np.linalg.norm(jac, axis=0)
    norms[norms == 0] = 1.0
    js = jac / norms
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    if check and (sv[-1] <= 1e-10 * sv[0]):
        v = np.abs(vt[-1])
        involved = [names[k] for k in np.argsort(v)[::-1][:3] if k < len(names) and v[k] > 0.2]
        raise DegenerateGeometryError(
            "the views do not determine all parameters (rank-deficient fit, condition "
            f"{sv[0] / max(sv[-1], 1e-300):.1e}); undetermined: "
            f"{', '.join(involved) or 'a combination of parameters'}. Add views at other "
            "angles or depths, or fix those parameters (fix=...)."
        )
    cov = (vt.T / np.maximum(sv, 1e-300) ** 2) @ vt
    cov = cov / np.outer(norms, norms)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None) * s2)


def _check_plausible(
    models: Sequence[Any], rows: Sequence[Sequence[View | None]], image_size: Any,
    poses: str, plane: np.ndarray,
) -> None:
    """Refuse pinhole fits that cannot be the real camera (:class:`ImplausibleFitError`)."""
    for c, (mdl, row) in enumerate(zip(models, rows, strict=True)):
        pin = getattr(mdl, "pinhole", mdl)
        if not isinstance(pin, PinholeModel):
            continue
        who = f"camera {c}: " if len(models) > 1 else ""
        uv = np.concatenate([v.image_xy for v in row if v is not None])
        size = max(image_size) if image_size else float(np.max(np.ptp(uv, axis=0)))
        fx, fy = pin.camera_matrix[0, 0], pin.camera_matrix[1, 1]
        if not (0.25 * size <= fx <= 100 * size and 0.25 * size <= fy <= 100 * size
                and 0.75 < fx / fy < 1.33):
            raise ImplausibleFitError(
                f"{who}the fit gave fx={fx:.4g} px, fy={fy:.4g} px for an image of about "
                f"{size:.0f} px: no real lens (fields of view of 0.6 to 127 degrees, nearly "
                "square pixels); the fit diverged or the labelling of the points is wrong. "
                "Check the detections (--report), the z values and --depth, or use model "
                "'soloff'."
            )
        if poses == "estimate" and len(row) > 1:
            # the views' mean depths: nominal (given coordinates) and as fitted
            dz_nom, dz_fit = [], []
            for i, v in enumerate(row):
                if v is None:
                    continue
                w = v.world_xyz
                w_fit = apply_pose(plane[i], w) if i > 0 else w
                dz_nom.append(float(np.mean((w @ pin.rotation.T + pin.tvec)[:, 2])))
                dz_fit.append(float(np.mean((w_fit @ pin.rotation.T + pin.tvec)[:, 2])))
            zs = np.array([np.mean(v.world_xyz[:, 2]) for v in row if v is not None])
            if np.ptp(zs) > 0 and np.ptp(dz_fit) < 0.2 * np.ptp(zs):
                raise ImplausibleFitError(
                    f"{who}poses='estimate' collapsed the views onto one plane (their "
                    f"depths span {np.ptp(dz_fit):.3g} mm, the given z {np.ptp(zs):.3g} mm): "
                    "parallel planes moved along the camera axis do not fix the focal "
                    "length when their positions are free. Use poses='known' (stages)."
                )


def estimate_plane_constants(model: Any, view: View, mask: np.ndarray | None = None) -> np.ndarray:
    """Rigid motion ``(rx, ry, rz, tx, ty, tz)`` of a view's target points that best explains
    where ``model`` sees them (the camera fixed): the a-posteriori plane constants.

    Parameters
    ----------
    model : camera model with ``project``
    view : View
    mask : ndarray of bool, optional
        Points to use (default all).

    Returns
    -------
    ndarray, shape (6,)
    """
    m = np.ones(len(view), bool) if mask is None else mask
    w, uv = view.world_xyz[m], view.image_xy[m]
    centre = w.mean(axis=0)

    def residual(p: np.ndarray) -> np.ndarray:
        # rotate about the points' centroid for a well-conditioned problem
        moved = apply_pose(np.concatenate((p[:3], np.zeros(3))), w - centre) + centre + p[3:]
        r = (model.project(moved) - uv).ravel()
        return np.where(np.isfinite(r), r, 1e3)

    p = least_squares(residual, np.zeros(6), method="lm", xtol=1e-14, ftol=1e-14).x
    # express as X' = R X + t about the world origin: t = c + t' - R c
    r = apply_pose(np.concatenate((p[:3], np.zeros(3))), centre[None])[0]
    return np.concatenate((p[:3], centre + p[3:] - r))


# --------------------------------------------------------------------------------------
# Public driver
# --------------------------------------------------------------------------------------
def _check_options(model: str, poses: str) -> None:
    if model not in MODELS:
        raise CalibrationError(
            f"model must be one of {', '.join(map(repr, MODELS))}; got {model!r}."
        )
    if poses not in _POSES:
        raise CalibrationError(f"poses must be 'known' or 'estimate'; got {poses!r}.")
    if poses == "estimate" and model not in ("pinhole", "pinhole-cylinder"):
        raise CalibrationError(
            f"poses='estimate' needs a physical camera model ('pinhole' or "
            f"'pinhole-cylinder'); the {model!r} mapping would absorb the target motion. "
            "Use poses='known' or model='pinhole'."
        )


def _linear_model(
    model: str, views: Sequence[View], masks: Sequence[np.ndarray], options: dict[str, Any]
) -> Any:
    w = np.concatenate([v.world_xyz[m] for v, m in zip(views, masks, strict=True)])
    uv = np.concatenate([v.image_xy[m] for v, m in zip(views, masks, strict=True)])
    size = options.get("image_size")
    if model == "soloff":
        return fit_polynomial(w, uv, order=3, order_z=2, image_size=size)
    if model == "polynomial":
        return fit_polynomial(
            w, uv, order=options.get("order", 3), order_z=options.get("order_z", 2),
            image_size=size,
        )
    return fit_rational(
        w, uv, order=options.get("order", 2),
        denominator_order=options.get("denominator_order", 1),
        order_z=options.get("order_z", 1), refine=options.get("refine", True), image_size=size,
    )


def _start_specs(
    model: str,
    camera_views: Sequence[Sequence[View | None]],
    masks: Sequence[Sequence[np.ndarray | None]],
    options: dict[str, Any],
    initial: Sequence[Any] | None,
) -> list[CameraSpec]:
    specs = []
    for c, (row, mrow) in enumerate(zip(camera_views, masks, strict=True)):
        start = None if initial is None else initial[c]
        pin_start = getattr(start, "pinhole", start)
        if pin_start is None:
            pairs = [(v, m) for v, m in zip(row, mrow, strict=True) if v is not None]
            w = np.concatenate([v.world_xyz[m] for v, m in pairs])
            uv = np.concatenate([v.image_xy[m] for v, m in pairs])
            pin_start = PinholeModel.from_vector(dlt_pinhole(w, uv), options.get("image_size"))
            if "skew" in set(options.get("fix", ())):
                vec = pin_start.vector
                vec[4] = 0.0
                pin_start = PinholeModel.from_vector(vec, options.get("image_size"))
        if model == "pinhole":
            specs.append(pinhole_spec(pin_start, options.get("fix", ()), options.get("image_size")))
        else:
            from .refraction import CylinderModel, cylinder_spec

            if not isinstance(start, CylinderModel) and start is None:
                w = np.concatenate([v.world_xyz for v in row if v is not None])
                depth = (w @ pin_start.rotation.T + pin_start.tvec)[:, 2]
                if np.mean(depth > 0) < 0.99:
                    raise CalibrationError(
                        "the linear (DLT) start puts the calibration points behind the camera: "
                        "the refraction is too strong to start from a plain pinhole. Pass "
                        "initial=PinholeModel(...) with the approximate camera (focal length, "
                        "position, orientation of the set-up)."
                    )
            if not isinstance(start, CylinderModel):
                start = _start_through_wall(pin_start, row, mrow, options)
                pin_start = getattr(start, "pinhole", pin_start)
            specs.append(cylinder_spec(pin_start, start, options))
    return specs


def _start_through_wall(
    pinhole: PinholeModel,
    views: Sequence[View | None],
    masks: Sequence[np.ndarray | None],
    options: dict[str, Any],
) -> Any:
    """Start values of a camera behind a refracting wall, from the plain pinhole start.

    The refraction is too strong to start the image-space fit from a plain pinhole, so the
    refractive indices are raised from 1 to their values in steps (a homotopy), refitting
    the pinhole with the wall fixed at each step, then the chosen cylinder parameters are
    freed. These fits minimise the object-space error (mm on the target plane: one ray
    trace per evaluation, no iterative projection). Returns a CylinderModel.
    """
    from dataclasses import replace

    from .refraction import Cylinder, CylinderModel, cylinder_spec

    cyl = options.get("cylinder")
    if not isinstance(cyl, Cylinder):
        return pinhole  # cylinder_spec raises the error for the user
    pairs = [(v, m) for v, m in zip(views, masks, strict=True) if v is not None]
    uv = np.concatenate([v.image_xy[m] for v, m in pairs])
    w = np.concatenate([v.world_xyz[m] for v, m in pairs])
    model = CylinderModel(pinhole, cyl)
    steps = [(1.0, ()), (1.0, options["fit_cylinder"])]
    for s, fit in steps:
        step = replace(
            model.cylinder,
            n_wall=1.0 + s * (cyl.n_wall - 1.0),
            n_fluid=1.0 + s * (cyl.n_fluid - 1.0),
            n_outside=1.0 + s * (cyl.n_outside - 1.0),
        )
        spec = cylinder_spec(model.pinhole, None, dict(options, cylinder=step, fit_cylinder=fit))
        full = spec.x0.copy()

        def residual(p: np.ndarray, spec: CameraSpec = spec, full: np.ndarray = full) -> np.ndarray:
            full[spec.free] = p
            hit = spec.build(full).back_project(uv, w[:, 2])
            r = (hit[:, :2] - w[:, :2]).ravel()
            return np.where(np.isfinite(r), r, 1e3)

        res = least_squares(residual, spec.x0[spec.free], method="lm", x_scale="jac")
        full[spec.free] = res.x
        model = spec.build(full)
    return model


def calibrate_cameras(
    camera_views: Sequence[Sequence[object | None]],
    *,
    model: str = "pinhole",
    poses: str = "known",
    fix: Iterable[str] = ("skew",),
    order: int | None = None,
    order_z: int | None = None,
    denominator_order: int = 1,
    refine: bool = True,
    cylinder: Any = None,
    fit_cylinder: Iterable[str] = ("axis", "radius"),
    initial: Sequence[Any] | None = None,
    outlier_threshold: float | None = None,
    max_outlier_iterations: int = 10,
    image_size: tuple[int, int] | None = None,
    check: bool = True,
) -> tuple[Calibration, ...]:
    """Calibrate several cameras that saw the same target poses, in one world frame.

    ``camera_views[c][v]`` is camera ``c``'s view of target pose ``v`` (``None`` where the
    camera did not see it). With ``poses="known"`` each camera is calibrated on its own;
    with ``poses="estimate"`` the plane constants of each pose are shared by all cameras and
    optimised with them. Options are those of :func:`calibrate`.

    Returns
    -------
    tuple of Calibration, one per camera.
    """
    _check_options(model, poses)
    n_views = max(len(row) for row in camera_views) if camera_views else 0
    rows: list[list[View | None]] = []
    for row in camera_views:
        converted = [None if v is None else as_views([v])[0] for v in row]
        rows.append(converted + [None] * (n_views - len(converted)))
    if not rows or n_views == 0:
        raise TooFewPointsError("no views given; pass at least one view per camera.")
    if poses == "estimate" and all(r[0] is None for r in rows):
        raise CalibrationError(
            "view 0 fixes the world frame when poses='estimate' and no camera saw it; put a "
            "view seen by a camera first."
        )
    options = {
        "order": 3 if order is None else order,
        "order_z": order_z,
        "denominator_order": denominator_order,
        "refine": refine,
        "fix": tuple(fix),
        "cylinder": cylinder,
        "fit_cylinder": tuple(fit_cylinder),
        "image_size": image_size,
    }
    if options["order_z"] is None:
        options["order_z"] = 2 if model == "polynomial" else 1
    if model == "rational" and order is None:
        options["order"] = 2
    if initial is not None and len(initial) != len(rows):
        raise CalibrationError(
            f"initial has {len(initial)} models for {len(rows)} cameras; give one per camera."
        )
    masks: list[list[np.ndarray | None]] = [
        [None if v is None else np.ones(len(v), bool) for v in row] for row in rows
    ]
    linear = model in ("polynomial", "soloff", "rational")
    if poses == "known" and len(rows) > 1:
        return tuple(
            calibrate_cameras(
                [row], model=model, poses=poses, fix=fix, order=order, order_z=order_z,
                denominator_order=denominator_order, refine=refine, cylinder=cylinder,
                fit_cylinder=fit_cylinder, initial=None if initial is None else [initial[c]],
                outlier_threshold=outlier_threshold,
                max_outlier_iterations=max_outlier_iterations, image_size=image_size,
                check=check,
            )[0]
            for c, row in enumerate(rows)
        )
    specs = None
    poses_est = None
    for _ in range(max(1, max_outlier_iterations + 1)):
        if linear:
            row = [v for v in rows[0] if v is not None]
            mrow = [m for m in masks[0] if m is not None]
            models = [_linear_model(model, row, mrow, options)]
            names: tuple[str, ...] = ()
            values = np.zeros(0)
            std = np.zeros(0)
            plane = np.zeros((n_views, 6))
        else:
            if specs is None:
                specs = _start_specs(model, rows, masks, options, initial)
            vecs, plane, jac, fun = _bundle(
                specs, rows, masks, n_views, poses == "estimate", poses_est
            )
            models = [s.build(v) for s, v in zip(specs, vecs, strict=True)]
            for s, v in zip(specs, vecs, strict=True):
                s.x0 = v
            poses_est = plane
            names = tuple(
                (f"cam{c}." if len(specs) > 1 else "") + n
                for c, s in enumerate(specs)
                for n, f in zip(s.names, s.free, strict=True)
                if f
            )
            if poses == "estimate":
                names += tuple(
                    f"view{v}.{n}" for v in range(1, n_views) for n in PLANE_CONSTANT_NAMES
                )
            values = np.concatenate(
                [v[s.free] for s, v in zip(specs, vecs, strict=True)] + [plane[1:].ravel()]
                if poses == "estimate" else [v[s.free] for s, v in zip(specs, vecs, strict=True)]
            )
            std = _std_from_jacobian(jac, fun, names, check)
            if check:
                _check_plausible(models, rows, image_size, poses, plane)
                for k, n in enumerate(names):
                    if n.endswith("fx") and std[k] > 0.1 * abs(values[k]):
                        raise ImplausibleFitError(
                            f"the views do not determine the focal length ({n} = "
                            f"{values[k]:.4g} ± {std[k]:.2g} px)"
                            + (": with poses='estimate' parallel planes leave the distance "
                               "free; use poses='known' or tilt the target between views."
                               if poses == "estimate" else
                               "; add views at other depths or angles.")
                        )
        worlds = [
            [
                None if v is None
                else (apply_pose(plane[i], v.world_xyz) if poses == "estimate" else v.world_xyz)
                for i, v in enumerate(row)
            ]
            for row in rows
        ]
        residuals = [
            [
                None if v is None else v.image_xy - mdl.project(w)
                for v, w in zip(row, wrow, strict=True)
            ]
            for mdl, row, wrow in zip(models, rows, worlds, strict=True)
        ]
        if outlier_threshold is None:
            break
        changed = False
        for c in range(len(rows)):
            for i, r in enumerate(residuals[c]):
                if r is None:
                    continue
                keep = np.linalg.norm(r, axis=1) <= outlier_threshold
                keep &= np.all(np.isfinite(r), axis=1)
                if not np.array_equal(keep, masks[c][i]):
                    changed = True
                    masks[c][i] = keep
        if not changed:
            break
    out = []
    for c, (mdl, row) in enumerate(zip(models, rows, strict=True)):
        seen = [i for i, v in enumerate(row) if v is not None]
        res = tuple(residuals[c][i] for i in seen)
        msk = tuple(masks[c][i] for i in seen)
        if poses == "estimate":
            pc = plane[seen]
        elif model in ("polynomial", "soloff", "rational") and options["order_z"] == 0:
            pc = np.full((len(seen), 6), np.nan)
        else:
            pc = np.array([estimate_plane_constants(mdl, row[i], masks[c][i]) for i in seen])
        if len(rows) > 1:
            prefix = f"cam{c}."
            sel = [k for k, n in enumerate(names) if n.startswith(prefix) or n.startswith("view")]
        else:
            sel = list(range(len(names)))
        out.append(
            Calibration(
                model=mdl,
                views=tuple(row[i] for i in seen),
                world_xyz=tuple(worlds[c][i] for i in seen),
                residuals=res,
                inliers=msk,
                rms=_rms(res, msk),
                view_rms=np.array([_rms([r], [m]) for r, m in zip(res, msk, strict=True)]),
                parameter_names=tuple(names[k].removeprefix(f"cam{c}.") for k in sel),
                parameters=values[sel] if len(values) else values,
                parameter_std=std[sel] if len(std) else std,
                plane_constants=pc,
                poses=poses,
            )
        )
    return tuple(out)


def calibrate(
    views: Sequence[object],
    *,
    model: str = "pinhole",
    poses: str = "known",
    fix: Iterable[str] = ("skew",),
    order: int | None = None,
    order_z: int | None = None,
    denominator_order: int = 1,
    refine: bool = True,
    cylinder: Any = None,
    fit_cylinder: Iterable[str] = ("axis", "radius"),
    initial: Any = None,
    outlier_threshold: float | None = None,
    max_outlier_iterations: int = 10,
    image_size: tuple[int, int] | None = None,
    centre_correction: bool = True,
    check: bool = True,
) -> Calibration:
    """Calibrate one camera from views of a target.

    Parameters
    ----------
    views : sequence of View, Detection or (image_xy, world_xyz)
        The marks seen in each target image with their world coordinates (mm).
    model : {'pinhole', 'polynomial', 'soloff', 'rational', 'pinhole-cylinder'}, keyword-only
        ``'pinhole'``: intrinsics, distortion ``k1 k2 p1 p2 k3`` and extrinsics, DLT start
        then non-linear least squares. ``'polynomial'``: ``order`` (default 3) in X, Y and
        ``order_z`` (default 2) in Z; ``order_z=0`` maps a single plane. ``'soloff'``: cubic
        in X, Y and quadratic in Z. ``'rational'``: numerator ``order`` (default 2),
        denominator ``denominator_order`` (default 1), ``order_z`` (default 1).
        ``'pinhole-cylinder'``: pinhole plus refraction through a cylindrical wall, see
        :class:`~pairs_cl.calvi.refraction.Cylinder` (``cylinder=`` gives the start values).
    poses : {'known', 'estimate'}, keyword-only
        ``'known'``: the world coordinates are exact (target on stages); the plane constants
        are then estimated a posteriori. ``'estimate'``: the world coordinates are nominal
        (target moved by hand) and the plane constants of every view but the first are
        optimised with the camera.
    fix : iterable of str, keyword-only
        Pinhole parameters held at their start value: names from ``INTRINSIC_NAMES`` /
        ``EXTRINSIC_NAMES`` or the groups ``'tangential'``, ``'radial'``, ``'distortion'``,
        ``'principal_point'``, ``'focal'``. Default: zero skew, as OpenCV.
    fit_cylinder : iterable of str, keyword-only
        Cylinder parameters to estimate: ``'axis'`` (position and direction), ``'radius'``
        (inner radius), ``'thickness'``, ``'n_wall'``, ``'n_fluid'``.
    initial : model, optional
        Start from this model instead of the linear (DLT) estimate.
    outlier_threshold : float, optional
        Points whose residual exceeds this many pixels are removed and the model refitted,
        until no point changes (at most ``max_outlier_iterations`` times).
    image_size : (width, height), optional
        Stored in the model for reports.
    check : bool
        Refuse implausible fits (:class:`ImplausibleFitError`): a pinhole focal length
        outside 0.25-100 times the image size or with fx/fy beyond 0.75-1.33, views
        collapsed onto one plane by ``poses="estimate"``, an RMS over 10 times the
        detection noise (and 0.5 px); rank-deficient fits raise
        :class:`DegenerateGeometryError`.
    centre_correction : bool
        For dot detections (views from :func:`detect` with the dots' ellipses): the centre
        of an imaged circle is not the image of its centre; once a model is fitted, each dot
        is moved by that perspective offset computed with the model (dot radius from the
        ellipses' size) and the model refitted, twice (the offset changes by < 1e-3 px
        after that). The returned views hold the corrected points.

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationError
        Unknown option values.
    TooFewPointsError
        Fewer points than the model has parameters.
    DegenerateGeometryError
        Points on a line, or on one plane for a 3-D model.
    """
    kw = dict(
        model=model, poses=poses, fix=fix, order=order, order_z=order_z,
        denominator_order=denominator_order, refine=refine, cylinder=cylinder,
        fit_cylinder=fit_cylinder, initial=None if initial is None else [initial],
        outlier_threshold=outlier_threshold, max_outlier_iterations=max_outlier_iterations,
        image_size=image_size, check=check,
    )
    items = list(views) if not hasattr(views, "image_xy") else [views]
    cal = calibrate_cameras([list(as_views(items))], **kw)[0]
    dots = [getattr(v, "axes_px", None) for v in items]
    if not centre_correction or any(a is None or not np.all(np.isfinite(a)) for a in dots):
        if check:
            _check_noise(cal, items)
        return cal
    from ._centres import dot_radius_mm, perspective_offset

    base = as_views(items)
    for _ in range(2):
        worlds = cal.world_xyz
        radius = dot_radius_mm(cal.model, np.concatenate(worlds), np.concatenate(dots))
        corrected = [
            View(v.image_xy + perspective_offset(cal.model, w, radius), v.world_xyz, v.name)
            for v, w in zip(base, worlds, strict=True)
        ]
        cal = calibrate_cameras([corrected], **kw)[0]
    if check:
        _check_noise(cal, items)
    return cal


def _check_noise(cal: Calibration, items: Sequence[Any]) -> None:
    """Refuse a fit whose RMS is far above the detection noise of the dots (the median
    per-dot std, times sqrt 2 for the two coordinates): 10 times, and at least 0.5 px."""
    stds = [getattr(v, "centre_std", None) for v in items]
    if any(s is None for s in stds):
        return
    s = np.concatenate(stds)
    s = s[np.isfinite(s)]
    if not len(s):
        return
    noise = float(np.median(s)) * np.sqrt(2.0)
    if cal.rms > max(10.0 * noise, 0.5):
        raise ImplausibleFitError(
            f"the fit leaves an RMS of {cal.rms:.3g} px, {cal.rms / noise:.0f} times the "
            f"detection noise ({noise:.3g} px): the model does not describe these points "
            "(wrong z values, --depth, or labelling; a model too simple). Check the "
            "detections (--report)."
        )
