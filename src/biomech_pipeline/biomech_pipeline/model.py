"""A loaded biorbd model with the names and checks the pipeline needs.

`BiomechModel.load(path)` takes any bioMod; `BiomechModel.default(options)`
generates the project's own (see `model_builder`). Arrays are numpy: markers
`(n, 3)` metres in the lab frame, q `(nq,)` in model DoF order.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline.model_builder import ModelOptions, build_biomod

# Muscle types whose force is affine in activation at fixed (q, qdot) with rigid
# tendons (biorbd notes): static optimization is then an exact QP.
AFFINE_MUSCLE_TYPES = ("hilldegroote", "hillthelen")
# Largest plausible marker coordinate in metres: beyond it the input is most
# likely in millimetres.
MAX_MARKER_COORDINATE_M = 20.0


DEFAULT_MODELS = Path(tempfile.gettempdir()) / "rgbd_models"  # generated default models


class InPlaceVector:
    """One biorbd vector refilled in place: `fill(values)` copies the values into the C++
    object's own storage and returns the object, to hand to biorbd's calls.

    Why: biorbd 1.12's Python binding leaks memory on every call given a numpy array where it
    takes a vector (130 B with the same array, 340 B with a fresh one, 620 B for a hand force;
    README, soak), while an object biorbd owns leaks nothing. The storage is found once, in
    the object's memory: the values themselves (a fixed-size `Vector3d`, `inline`) or Eigen's
    data pointer beside the size (a generalized vector); then checked: values written there
    must be what biorbd's own `to_array` reads back. Where that fails (another layout),
    `fill` builds a new object from the values (correct, leaking) and `in_place` is False."""

    def __init__(self, kind: type, size: int, inline: bool = False) -> None:
        self._kind, self.size, self._inline = kind, size, inline
        probe = np.arange(1.0, size + 1.0) * np.pi
        self.vector = self._build(probe)
        self._view = self._storage_view(probe) if size else None
        self.in_place = self._view is not None

    def _build(self, values: np.ndarray) -> object:
        return self._kind(*values) if self._inline else self._kind(values)

    def _storage_view(self, probe: np.ndarray) -> np.ndarray | None:
        """A numpy view on the vector's values, or None when they are not found or the
        view does not write what biorbd reads."""
        address = int(self.vector.this)
        if self._inline:  # the values inside the object, after its other members
            words = 16
            doubles = np.ctypeslib.as_array((ctypes.c_double * words).from_address(address))
            starts = [
                k
                for k in range(words - self.size + 1)
                if np.array_equal(doubles[k : k + self.size], probe)
            ]
            candidates = [address + 8 * k for k in starts]
        else:  # a data pointer, then the size (after a virtual table pointer or not)
            slots = (ctypes.c_uint64 * 3).from_address(address)
            candidates = [slots[k - 1] for k in (1, 2) if slots[k] == self.size and slots[k - 1]]
        for data in candidates:
            view = np.ctypeslib.as_array((ctypes.c_double * self.size).from_address(data))
            if not np.array_equal(view, probe):
                continue
            view[:] = -2.0 * probe
            if np.array_equal(np.asarray(self.vector.to_array()).ravel(), -2.0 * probe):
                view[:] = 0.0
                return view
            view[:] = probe
        return None

    def fill(self, values: np.ndarray) -> object:
        """The biorbd vector holding `values` (size,) (float64 copy)."""
        if self._view is None:
            return self._build(np.asarray(values, dtype=np.float64))
        self._view[:] = values
        return self.vector


class ModelError(ValueError):
    """A model that cannot be used, or input that does not fit the model."""


@dataclass(frozen=True)
class ModelNames:
    """Names in model order."""

    dofs: tuple[str, ...]
    segments: tuple[str, ...]
    markers: tuple[str, ...]
    technical_markers: tuple[str, ...]
    muscles: tuple[str, ...]


class BiomechModel:
    """A biorbd model and its names."""

    def __init__(self, biorbd_model: object, path: Path) -> None:
        self.biorbd = biorbd_model
        self.path = path
        m = biorbd_model
        markers = tuple(n.to_string() for n in m.markerNames())
        technical = tuple(n.to_string() for n in m.technicalMarkerNames())
        self.names = ModelNames(
            dofs=tuple(n.to_string() for n in m.nameDof()),
            segments=tuple(m.segment(i).name().to_string() for i in range(m.nbSegment())),
            markers=markers,
            technical_markers=technical,
            muscles=tuple(n.to_string() for n in m.muscleNames()),
        )
        self.nq = m.nbQ()
        self.n_muscles = m.nbMuscles()
        self.q_lower, self.q_upper = self._joint_ranges()
        import biorbd

        # muscle states at activation 0 and 1, built once: static optimization
        # evaluates the forces at both to get the affine force model
        self.states_at_zero = [biorbd.State(0.0, 0.0) for _ in range(self.n_muscles)]
        self.states_at_one = [biorbd.State(1.0, 1.0) for _ in range(self.n_muscles)]
        # the vectors every per-frame call hands to biorbd, refilled in place (no leak)
        self.q_vector = InPlaceVector(biorbd.GeneralizedCoordinates, self.nq)
        self.qdot_vector = InPlaceVector(biorbd.GeneralizedVelocity, self.nq)
        self.qddot_vector = InPlaceVector(biorbd.GeneralizedAcceleration, self.nq)

    @classmethod
    def load(cls, path: Path | str) -> BiomechModel:
        """Load a bioMod file; clear error if it is missing or does not parse."""
        import biorbd

        path = Path(path)
        if not path.is_file():
            raise ModelError(f"model file {path} does not exist")
        if path.suffix.lower() == ".osim":
            raise ModelError(
                f"{path} is an OpenSim model: convert it once, checked against OpenSim, with"
                f" `python -m biomech_pipeline.commands.osim {path} --out"
                f" {path.with_suffix('.bioMod')}`"
                " and name the bioMod in the mapping (`scale` converts a .osim itself)"
            )
        try:
            model = biorbd.Model(str(path))
        except Exception as err:  # biorbd raises plain RuntimeErrors from C++
            raise ModelError(f"biorbd cannot load {path}: {err}") from err
        return cls(model, path)

    @classmethod
    def default(cls, options: ModelOptions | None = None) -> BiomechModel:
        """Generate and load the default model. Its bioMod is written once per distinct
        model, in the temporary folder's `rgbd_models/<hash of its text>/default.bioMod`
        (under a temporary name, then renamed: a reader never sees half a file), and
        reused by later loads: loads leave nothing behind (one temporary folder each,
        before)."""
        text = build_biomod(options)
        folder = DEFAULT_MODELS / hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
        path = folder / "default.bioMod"
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            folder.mkdir(parents=True, exist_ok=True)
            partial = folder / f".default.bioMod.{os.getpid()}.{threading.get_ident()}"
            partial.write_text(text, encoding="utf-8")
            os.replace(partial, path)
        return cls.load(path)

    def _joint_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) per DoF (rad or m) from the bioMod's ranges. Unbounded (+-inf): a
        rotation whose range spans a whole turn or more, and a DoF with biorbd's default
        range (+-pi, what a bioMod without `ranges` gets)."""
        b = self.biorbd
        lower = np.array([r.min() for i in range(b.nbSegment()) for r in b.segment(i).QRanges()])
        upper = np.array([r.max() for i in range(b.nbSegment()) for r in b.segment(i).QRanges()])
        if lower.size != self.nq:
            raise ModelError(f"{self.path}: {lower.size} ranges for {self.nq} DoFs")
        rotation = np.array(["_Rot" in name for name in self.names.dofs], dtype=bool)
        default = (np.abs(lower + np.pi) < 1e-9) & (np.abs(upper - np.pi) < 1e-9)
        free = default | (rotation & (upper - lower >= 2 * np.pi - 1e-3))
        return np.where(free, -np.inf, lower), np.where(free, np.inf, upper)

    def root_rotation_dofs(self) -> tuple[int, ...]:
        """Indices of the rotations of the root: the first segment with DoFs when it hangs
        on the lab, directly or through segments without DoFs (a free thorax, also below
        the `root` segment biobuddy writes), none when a segment on its way to the lab
        moves (a clavicle on a moving thorax)."""
        segments = [self.biorbd.segment(i) for i in range(self.biorbd.nbSegment())]
        by_name = {s.name().to_string(): s for s in segments}
        first = 0
        for segment in segments:
            if segment.nbDof():
                parent = by_name.get(segment.parent().to_string())
                while parent is not None:
                    if parent.nbDof():
                        return ()
                    parent = by_name.get(parent.parent().to_string())
                dofs = range(first, first + segment.nbDof())
                return tuple(k for k in dofs if "_Rot" in self.names.dofs[k])
        return ()

    def muscle_types(self) -> tuple[str, ...]:
        """biorbd muscle type names, in muscle order."""
        import biorbd

        names = {
            getattr(biorbd, "IDEALIZED_ACTUATOR", None): "idealizedactuator",
            getattr(biorbd, "HILL", None): "hill",
            getattr(biorbd, "HILL_THELEN", None): "hillthelen",
            getattr(biorbd, "HILL_DE_GROOTE", None): "hilldegroote",
        }
        return tuple(
            names.get(self.biorbd.muscle(i).type(), "other") for i in range(self.n_muscles)
        )

    def require_affine_muscles(self) -> None:
        """Raise unless every muscle is of an affine type (static optimization is a QP)."""
        bad = [
            f"{name} ({kind})"
            for name, kind in zip(self.names.muscles, self.muscle_types(), strict=True)
            if kind not in AFFINE_MUSCLE_TYPES
        ]
        if bad:
            raise ModelError(
                f"muscles {', '.join(bad)} are not of an affine type; static optimization needs"
                f" {' or '.join(AFFINE_MUSCLE_TYPES)} (change 'type' in {self.path})"
            )

    def check_markers(self, markers_m: np.ndarray) -> np.ndarray:
        """Markers as (n_technical, 3) float64 metres; raise on shape, inf or mm-looking input."""
        markers = np.asarray(markers_m, dtype=np.float64)
        n = len(self.names.technical_markers)
        if markers.shape != (n, 3):
            raise ModelError(f"markers have shape {markers.shape}; expected ({n}, 3)")
        if np.isinf(markers).any():
            raise ModelError("markers contain inf; mark missing markers with NaN")
        finite = markers[~np.isnan(markers)]
        if finite.size and np.abs(finite).max() > MAX_MARKER_COORDINATE_M:
            raise ModelError(
                f"a marker coordinate is {np.abs(finite).max():.1f}: markers must be in metres"
                " (these look like millimetres; divide by 1000)"
            )
        return markers

    def technical_markers(self, q: np.ndarray) -> np.ndarray:
        """Technical marker positions (n, 3) in the lab frame for q."""
        q_vector = self.q_vector.fill(q)
        return np.array([m.to_array() for m in self.biorbd.technicalMarkers(q_vector)])

    def technical_markers_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(marker position)/dq, shape (n, 3, nq)."""
        q_vector = self.q_vector.fill(q)
        return np.array([j.to_array() for j in self.biorbd.technicalMarkersJacobian(q_vector)])

    def markers(self, q: np.ndarray) -> np.ndarray:
        """All marker positions (n_markers, 3) in the lab frame for q."""
        return np.array([m.to_array() for m in self.biorbd.markers(self.q_vector.fill(q))])

    def segment_frame(self, q: np.ndarray, index: int) -> np.ndarray:
        """Homogeneous transform (4, 4) of segment `index` in the lab frame for q."""
        return self.biorbd.globalJCS(self.q_vector.fill(q), index).to_array()

    def segment_index(self, name: str) -> int:
        """Index of a segment; clear error listing the model's segments."""
        try:
            return self.names.segments.index(name)
        except ValueError as err:
            raise ModelError(
                f"segment {name!r} is not in the model; segments: {', '.join(self.names.segments)}"
            ) from err
