"""Synthetic RGBD camera: renders a body of capsules and flat square markers.

Everything is in the color camera's optical frame (metres; x right, y down,
z forward). The renderer casts one ray per pixel through the lens model
(pinhole + OpenCV `plumb_bob` distortion of `CameraIntrinsics`), intersects
the capsules (cylinders with spherical caps) and a back wall, shades them
(Lambert + ambient, per-capsule albedo), and paints each marker — a flat
white square on the skin, `size_m` wide, facing `normal` — where it is not
hidden. Depth is aligned to color by construction: the z of the first hit per
color pixel, in millimetres (depth_scale 0.001), 0 where there is no return.

Sensor effects (`RenderEffects`), all seeded: depth noise growing with z^2,
1 mm quantization, random and edge dropouts, color noise, slow lighting
drift, motion blur (averaged sub-frames), all adjustable; `EFFECT_PRESETS`
holds "easy", "hard" and "low_contrast" (grey markers, uneven light, depth holes
under markers).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgbd_camera.camera_model import project_points
from rgbd_camera.frames import CameraIntrinsics

WALL_DEPTH_M = 2.4
SUPERSAMPLING = 4  # sub-pixels per pixel side for marker edges


class RenderError(ValueError):
    """Scene or effect settings that cannot be rendered."""


@dataclass(frozen=True)
class Capsule:
    """A body part: segment p0-p1 (3,) m with a radius (m) and a BGR albedo in [0, 1]."""

    p0: np.ndarray
    p1: np.ndarray
    radius_m: float
    albedo_bgr: tuple[float, float, float] = (0.55, 0.62, 0.78)


@dataclass(frozen=True)
class MarkerPatch:
    """A flat square marker: centre (3,) m, outward unit normal (3,), edge length (m)."""

    name: str
    center: np.ndarray
    normal: np.ndarray
    size_m: float = 0.02


@dataclass(frozen=True)
class RenderEffects:
    """Sensor imperfections; zeros switch an effect off.

    depth_noise_at_1m_m: depth noise SD at 1 m (SD grows with z^2);
    depth_dropout: fraction of random invalid pixels; edge_dropout_px: band
    of invalid pixels along depth edges; color_noise: SD in grey levels;
    lighting_drift: relative amplitude of a slow gain change (period
    lighting_period_s); motion_blur_samples: sub-frames averaged per frame;
    marker_grey: the markers' reflectance relative to white (1: white; real flat markers
    under real light can be as grey as lit skin); uneven_light: the light's falloff
    across the image, the relative loss from the brightest corner (upper left) to the
    farthest one (a lamp beside the subject, not a diffuse room light);
    marker_depth_holes: probability, per marker and frame, that the depth camera
    returns nothing over the marker and a one-pixel rim (a reflective or dark patch
    under an active stereo camera).
    """

    depth_noise_at_1m_m: float = 0.0
    depth_dropout: float = 0.0
    edge_dropout_px: int = 0
    color_noise: float = 0.0
    lighting_drift: float = 0.0
    lighting_period_s: float = 7.0
    motion_blur_samples: int = 1
    marker_grey: float = 1.0
    uneven_light: float = 0.0
    marker_depth_holes: float = 0.0

    def __post_init__(self) -> None:
        if self.motion_blur_samples < 1:
            raise RenderError("motion_blur_samples must be at least 1")
        if (
            min(
                self.depth_noise_at_1m_m,
                self.depth_dropout,
                self.color_noise,
                self.lighting_drift,
                self.edge_dropout_px,
            )
            < 0
        ):
            raise RenderError(f"{self}: effect sizes must be >= 0")
        if not (0 < self.marker_grey <= 1 and 0 <= self.uneven_light < 1):
            raise RenderError(f"{self}: marker_grey in (0, 1], uneven_light in [0, 1)")
        if not 0 <= self.marker_depth_holes <= 1:
            raise RenderError(f"{self}: marker_depth_holes is a probability")


EFFECT_PRESETS = {
    "ideal": RenderEffects(),
    "easy": RenderEffects(
        depth_noise_at_1m_m=0.001,
        depth_dropout=0.002,
        edge_dropout_px=1,
        color_noise=2.0,
        lighting_drift=0.03,
    ),
    "hard": RenderEffects(
        depth_noise_at_1m_m=0.002,
        depth_dropout=0.01,
        edge_dropout_px=2,
        color_noise=5.0,
        lighting_drift=0.10,
        motion_blur_samples=3,
    ),
    # what the set-up page and the tracker meet outside the project's own renders (the
    # issue's independent renderer: forearm markers at grey ~167 on skin at 130-144):
    # grey markers, a lamp's falloff, depth holes under markers
    "low_contrast": RenderEffects(
        depth_noise_at_1m_m=0.001,
        depth_dropout=0.002,
        edge_dropout_px=1,
        color_noise=2.0,
        lighting_drift=0.03,
        marker_grey=0.72,
        uneven_light=0.35,
        marker_depth_holes=0.15,
    ),
}


def d455_color_intrinsics(width: int = 848, height: int = 480) -> CameraIntrinsics:
    """D455-like color intrinsics at 848x480 (original-implementation.md: fx ~ 420)."""
    return CameraIntrinsics(
        width=width,
        height=height,
        fx=420.1,
        fy=419.7,
        ppx=424.6,
        ppy=239.3,
        distortion_model="plumb_bob",
        distortion_coeffs=(-0.055, 0.066, 0.0004, 0.0007, -0.021),
    )


@dataclass
class _Scene:
    depth: np.ndarray  # (H, W) metres, inf = nothing
    shade: np.ndarray  # (H, W, 3) float BGR in [0, 1]
    holes: np.ndarray  # (H, W) bool: no depth return (a marker's depth hole)


class SyntheticCamera:
    """Renders color (bgr8) and aligned depth (16UC1, mm) frames of a capsule body."""

    def __init__(self, intrinsics: CameraIntrinsics, effects: RenderEffects, seed: int = 0) -> None:
        if intrinsics.distortion_model != "plumb_bob":
            raise RenderError(
                f"distortion model {intrinsics.distortion_model!r}; the renderer uses plumb_bob"
            )
        self.intrinsics = intrinsics
        self.effects = effects
        self.rng = np.random.default_rng(seed)
        h, w = intrinsics.height, intrinsics.width
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
        normalized = cv2.undistortPoints(
            pixels, intrinsics.matrix, np.asarray(intrinsics.distortion_coeffs)
        )
        rays = np.concatenate([normalized.reshape(h, w, 2), np.ones((h, w, 1))], axis=2)
        self.rays = rays / np.linalg.norm(rays, axis=2, keepdims=True)  # unit directions
        self.ray_z = self.rays[..., 2]
        # direction the light travels: from the upper left, behind the camera
        self.light = np.array([0.3, 0.6, 0.75]) / np.linalg.norm([0.3, 0.6, 0.75])
        corner = np.hypot(u / w, v / h) / np.sqrt(2.0)  # 0 at the upper left, 1 opposite
        self.illumination = 1.0 - effects.uneven_light * corner

    # ------------------------------------------------------------ geometry

    def _bbox(self, points: np.ndarray, margin_m: float) -> tuple[slice, slice] | None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if (points[:, 2] <= 0.05).all():
            return None
        corners = []
        for p in points:
            for dx in (-margin_m, margin_m):
                for dy in (-margin_m, margin_m):
                    corners.append(p + np.array([dx, dy, -margin_m]))
        corners = np.array(corners)
        corners[:, 2] = np.maximum(corners[:, 2], 0.05)
        pixels = project_points(corners, self.intrinsics)
        h, w = self.intrinsics.height, self.intrinsics.width
        u0, v0 = np.floor(pixels.min(axis=0)).astype(int) - 2
        u1, v1 = np.ceil(pixels.max(axis=0)).astype(int) + 3
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        if u0 >= u1 or v0 >= v1:
            return None
        return slice(v0, v1), slice(u0, u1)

    def _capsule(self, scene: _Scene, capsule: Capsule) -> None:
        box = self._bbox(np.stack([capsule.p0, capsule.p1]), capsule.radius_m)
        if box is None:
            return
        d = self.rays[box]  # (h, w, 3)
        a, b, r = np.asarray(capsule.p0, float), np.asarray(capsule.p1, float), capsule.radius_m
        axis = b - a
        length = np.linalg.norm(axis)
        axis_u = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
        # cylinder: |(t d - a) x axis_u| = r, with 0 <= (t d - a) . axis_u <= length
        d_perp = d - (d @ axis_u)[..., None] * axis_u
        a_perp = -a - (-a @ axis_u) * axis_u
        qa = np.einsum("ijk,ijk->ij", d_perp, d_perp)
        qb = 2 * d_perp @ a_perp
        qc = a_perp @ a_perp - r * r
        disc = qb * qb - 4 * qa * qc
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-qb - np.sqrt(disc)) / (2 * qa)
        hit = (disc >= 0) & (t > 0)
        point = t[..., None] * d
        along = (point - a) @ axis_u
        hit &= (along >= 0) & (along <= length)
        best = np.where(hit, t, np.inf)
        radial = point - a - along[..., None] * axis_u
        normal = np.where(hit[..., None], radial / r, 0.0)
        # spherical caps
        for center in (a, b):
            bq = d @ center
            disc = bq * bq - (center @ center - r * r)
            with np.errstate(invalid="ignore"):
                t = bq - np.sqrt(disc)
            closer = (disc >= 0) & (t > 0) & (t < best)
            best = np.where(closer, t, best)
            normal = np.where(closer[..., None], (t[..., None] * d - center) / r, normal)
        z = best * self.ray_z[box]
        front = z < scene.depth[box]
        scene.depth[box] = np.where(front, z, scene.depth[box])
        lambert = np.clip(-(normal @ self.light), 0.0, 1.0)
        shade = (0.35 + 0.65 * lambert)[..., None] * np.asarray(capsule.albedo_bgr)
        scene.shade[box] = np.where(front[..., None], shade, scene.shade[box])

    def _marker(self, scene: _Scene, marker: MarkerPatch, tolerance_m: float) -> None:
        """Paint a square with anti-aliased edges (4x4 sub-pixel coverage)."""
        c = np.asarray(marker.center, float)
        n = np.asarray(marker.normal, float)
        n = n / np.linalg.norm(n)
        if n @ c >= 0:  # faces away from the camera
            return
        box = self._bbox(c[None], marker.size_m)
        if box is None:
            return
        rows, cols = box
        s = SUPERSAMPLING
        offsets = (np.arange(s) + 0.5) / s - 0.5
        v, u = np.meshgrid(
            np.arange(rows.start, rows.stop), np.arange(cols.start, cols.stop), indexing="ij"
        )
        sub_u = (u[..., None, None] + offsets[None, None, None, :]).repeat(s, axis=2)
        sub_v = (v[..., None, None] + offsets[None, None, :, None]).repeat(s, axis=3)
        pixels = np.stack([sub_u, sub_v], axis=-1).reshape(-1, 1, 2)
        normalized = cv2.undistortPoints(
            pixels, self.intrinsics.matrix, np.asarray(self.intrinsics.distortion_coeffs)
        )
        d = np.concatenate([normalized.reshape(-1, 2), np.ones((pixels.shape[0], 1))], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (c @ n) / (d @ n)  # ray parameter with unnormalized rays: z = t
        offset = t[:, None] * d - c
        u_axis = np.cross(n, [0.0, 1.0, 0.0])
        if np.linalg.norm(u_axis) < 1e-6:
            u_axis = np.cross(n, [1.0, 0.0, 0.0])
        u_axis /= np.linalg.norm(u_axis)
        v_axis = np.cross(n, u_axis)
        half = marker.size_m / 2
        inside = (np.abs(offset @ u_axis) <= half) & (np.abs(offset @ v_axis) <= half) & (t > 0)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        z = t.reshape(*shape, s * s)
        visible = inside.reshape(*shape, s * s) & (z <= scene.depth[box][..., None] + tolerance_m)
        coverage = visible.mean(axis=2)
        if not coverage.any():
            return
        z_center = np.where(visible, z, 0.0).sum(axis=2) / np.maximum(visible.sum(axis=2), 1)
        covered = coverage >= 0.5
        scene.depth[box] = np.where(covered, z_center, scene.depth[box])
        holes = self.effects.marker_depth_holes  # drawn only when on: the seeded stream stays
        if holes and self.rng.random() < holes:
            rim = cv2.dilate((coverage > 0).astype(np.uint8), np.ones((3, 3), np.uint8))
            scene.holes[box] |= rim.astype(bool)
        white = self.effects.marker_grey * (0.92 + 0.08 * np.clip(-(n @ self.light), 0.0, 1.0))
        scene.shade[box] = (
            scene.shade[box] * (1 - coverage[..., None]) + white * coverage[..., None]
        )

    def _scene(self, capsules: list[Capsule], markers: list[MarkerPatch]) -> _Scene:
        h, w = self.intrinsics.height, self.intrinsics.width
        depth = np.full((h, w), WALL_DEPTH_M)  # a back wall facing the camera
        shade = np.empty((h, w, 3))
        shade[:] = (0.16, 0.17, 0.18)
        scene = _Scene(depth, shade, np.zeros((h, w), dtype=bool))
        for capsule in capsules:
            self._capsule(scene, capsule)
        for marker in markers:
            self._marker(scene, marker, tolerance_m=0.03)
        return scene

    # ------------------------------------------------------------ rendering

    def render(
        self,
        scenes: list[tuple[list[Capsule], list[MarkerPatch]]],
        time_s: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Color (H, W, 3) bgr8 and depth (H, W) uint16 mm of one frame.

        `scenes` are the sub-frame states within the exposure (one for no
        motion blur); depth comes from the middle one. `self.true_depth_m` keeps that
        sub-frame's depth before any sensor effect (m, inf = nothing): what is really
        in front of the camera, for ground truth (a marker in a depth hole is still seen
        in the color image).
        """
        fx = self.effects
        rendered = [self._scene(c, m) for c, m in scenes]
        shade = np.mean([s.shade for s in rendered], axis=0)
        depth_m = rendered[len(rendered) // 2].depth.copy()
        self.true_depth_m = rendered[len(rendered) // 2].depth
        gain = 1.0 + fx.lighting_drift * np.sin(2 * np.pi * time_s / fx.lighting_period_s)
        color = shade * 255.0 * gain
        if fx.uneven_light:
            color *= self.illumination[..., None]
        if fx.color_noise:
            color += self.rng.normal(0.0, fx.color_noise, color.shape)
        color = np.clip(np.rint(color), 0, 255).astype(np.uint8)
        if fx.depth_noise_at_1m_m:
            depth_m += (
                self.rng.normal(0.0, 1.0, depth_m.shape) * fx.depth_noise_at_1m_m * depth_m**2
            )
        depth_mm = np.rint(depth_m * 1000.0)
        invalid = ~np.isfinite(depth_mm) | rendered[len(rendered) // 2].holes
        if fx.depth_dropout:
            invalid |= self.rng.random(depth_mm.shape) < fx.depth_dropout
        if fx.edge_dropout_px:
            clean = np.rint(rendered[len(rendered) // 2].depth * 1000.0)
            jumps = np.zeros_like(invalid)
            jumps[:, 1:] |= np.abs(np.diff(clean, axis=1)) > 30
            jumps[1:, :] |= np.abs(np.diff(clean, axis=0)) > 30
            kernel = np.ones((2 * fx.edge_dropout_px + 1,) * 2, np.uint8)
            jumps = cv2.dilate(jumps.astype(np.uint8), kernel).astype(bool)
            invalid |= jumps & (self.rng.random(depth_mm.shape) < 0.5)
        depth_mm[invalid] = 0
        return color, np.clip(depth_mm, 0, 65535).astype(np.uint16)
