"""The CalVi tab's presenter: target images (one camera, one or more planes), detection,
the fit of a camera model, residuals, the model file.  Plain numpy/scipy through
:mod:`pairs_cl.calvi`; the window runs :meth:`CalViSession.detect_all` and
:meth:`CalViSession.calibrate` in a worker thread, never on its event loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pairs_cl.errors import ConfigError, PairsError

from .fields import positive_number

__all__ = ["TargetImage", "CalViSession"]

TARGETS = ("dots", "chessboard")


@dataclass
class TargetImage:
    path: Path
    z: float = 0.0
    detection: object | None = None  # pairs_cl.calvi.Detection
    error: str = ""

    @property
    def status(self) -> str:
        if self.error:
            return self.error
        if self.detection is None:
            return "not detected yet"
        return f"{len(self.detection)} points"


class CalViSession:
    """One camera's calibration from images of a target at known z (mm)."""

    def __init__(self, *, pitch: float = 10.0, target: str = "dots", model: str = "pinhole"):
        self.images: list[TargetImage] = []
        self.pitch = pitch
        self.target = target
        self.model = model
        self.calibration = None

    def set_options(self, *, pitch=None, target=None, model=None) -> None:
        from pairs_cl.calvi import MODELS

        if pitch is not None:
            self.pitch = positive_number(pitch, "target pitch", "mm")
        if target is not None:
            if target not in TARGETS:
                raise ConfigError(f"target must be one of {', '.join(TARGETS)}; got {target!r}")
            self.target = target
        if model is not None:
            if model not in MODELS:
                raise ConfigError(f"model must be one of {', '.join(MODELS)}; got {model!r}")
            self.model = model

    def add(self, path, z: float = 0.0) -> TargetImage:
        try:
            z = float(z)
        except (TypeError, ValueError):
            raise ConfigError(f"the z of a target plane must be a number (mm); got {z!r}") \
                from None
        item = TargetImage(Path(path), z)
        self.images.append(item)
        self.calibration = None
        return item

    def remove(self, index: int) -> None:
        del self.images[index]
        self.calibration = None

    def detect_all(self) -> list[str]:
        """Detect the marks of every image; returns the problems (also kept per image)."""
        from pairs_cl.calvi import detect
        from pairs_cl.images import read_image

        problems = []
        for k, item in enumerate(self.images):
            try:
                img = np.asarray(read_image(item.path), np.float64)
                if img.ndim == 3:
                    img = img.mean(axis=2)
                item.detection = detect(img, pitch=self.pitch, z=item.z, target=self.target,
                                        name=f"{item.path.name} (z {item.z:g})")
                item.error = ""
            except PairsError as exc:
                item.detection, item.error = None, str(exc)
                problems.append(f"image {k} {item.path.name}: {exc}")
        self.calibration = None
        return problems

    def calibrate(self):
        """Fit the model to the detected views; a PairsError says what is missing."""
        from pairs_cl.calvi import calibrate

        views = [i.detection for i in self.images if i.detection is not None and len(i.detection)]
        if not views:
            raise ConfigError("no detected target: add target images and press Detect first")
        shape = next(i.detection.image_shape for i in self.images if i.detection is not None)
        self.calibration = calibrate(views, model=self.model,
                                     image_size=(int(shape[1]), int(shape[0])))
        return self.calibration

    def report(self) -> str:
        from pairs_cl.calvi import residual_table

        if self.calibration is None:
            return ""
        return residual_table(self.calibration)

    def save(self, path) -> Path:
        from pairs_cl.calvi import save

        if self.calibration is None:
            raise ConfigError("nothing to save: calibrate first")
        save(self.calibration, path)
        return Path(path)
