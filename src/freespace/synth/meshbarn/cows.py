"""Cows as meshes: a head lofted along a swept, tapering superellipse profile, ears and horns, a neck lofted
along a curve from the head to the shoulder, a superquadric body and four tapered legs.

World frame W (metres): x along the fence, y horizontal into the pen (the alley at y < 0), z up from the alley
floor. A cow stands in the pen facing -y; its head is placed by the poll (the top of the head between the
ears) and the snout direction; its shoulder stays behind the fence whatever the head does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from freespace.synth.meshbarn.fences import Part
from freespace.synth.meshbarn.mesh import Mesh, loft, merge, rotation_between, rotation_xyz, superquadric, tube

# Head profile along the snout, fractions of the head length: (s, half width, half height, drop of the forehead
# line), metres at scale 1 -- widest at the eyes, deepest at the jaw, a blunt muzzle.
_HEAD_PROFILE = np.array(
    [
        (0.00, 0.070, 0.070, 0.000),
        (0.10, 0.100, 0.105, 0.012),
        (0.28, 0.108, 0.125, 0.035),
        (0.50, 0.090, 0.112, 0.045),
        (0.70, 0.076, 0.092, 0.045),
        (0.88, 0.078, 0.078, 0.040),
        (1.00, 0.060, 0.050, 0.035),
    ]
)


@dataclass(frozen=True)
class CowShape:
    """Sizes of one cow, metres (scale already applied), and whether it has horns."""

    scale: float
    head_length: float
    head_width: float
    neck_width: float
    neck_height: float
    body: tuple[float, float, float]
    body_exponents: tuple[float, float]
    shoulder_height: float
    horns: bool

    def to_dict(self) -> dict[str, Any]:
        return {"scale": self.scale, "head_length_m": self.head_length, "horns": self.horns}


def draw_shape(rng: np.random.Generator) -> CowShape:
    """A random cow: a heifer (scale ~0.85) to a big cow (~1.15)."""
    s = float(rng.uniform(0.85, 1.15))
    return CowShape(
        scale=s,
        head_length=s * float(rng.uniform(0.46, 0.56)),
        head_width=float(rng.uniform(0.9, 1.1)),
        neck_width=s * float(rng.uniform(0.14, 0.18)),
        neck_height=s * float(rng.uniform(0.2, 0.26)),
        body=(s * float(rng.uniform(0.3, 0.36)), s * float(rng.uniform(0.75, 0.9)), s * float(rng.uniform(0.33, 0.4))),
        body_exponents=(float(rng.uniform(0.5, 0.8)), float(rng.uniform(0.6, 0.9))),
        shoulder_height=s * float(rng.uniform(1.05, 1.25)),
        horns=bool(rng.random() < 0.3),
    )


def head_frame(pitch_deg: float, yaw_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) columns: snout direction a (pitch > 0 down, yaw > 0 toward +x, facing -y at 0), lateral b, up c
    (``a x b = c``), the head turned by ``roll_deg`` about the snout."""
    p, y = math.radians(pitch_deg), math.radians(yaw_deg)
    a = np.array([math.sin(y) * math.cos(p), -math.cos(y) * math.cos(p), -math.sin(p)])
    b = np.cross([0.0, 0.0, 1.0], a)
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    r = math.radians(roll_deg)
    b, c = math.cos(r) * b + math.sin(r) * c, -math.sin(r) * b + math.cos(r) * c
    return np.stack([a, b, c], axis=1)


def head_meshes(shape: CowShape, poll: np.ndarray, frame: np.ndarray, part: Part) -> list[Mesh]:
    """Head, ears and horns (names ``cow_head``, ``cow_ear``, ``cow_horn``) with the poll at ``poll`` (W)."""
    a, b, c = frame[:, 0], frame[:, 1], frame[:, 2]
    s = np.linspace(0.0, 1.0, 14)
    prof = np.stack([np.interp(s, _HEAD_PROFILE[:, 0], _HEAD_PROFILE[:, k]) for k in range(1, 4)], axis=1)
    sc = shape.scale
    # The top of every section on the forehead line (which bends down a little toward the muzzle): the centre
    # line sits the section's half height below it.
    spine = poll + np.outer(s * shape.head_length, a) - np.outer((prof[:, 1] + prof[:, 2]) * sc, c)
    head = loft(
        spine,
        prof[:, 0] * sc * shape.head_width,
        prof[:, 1] * sc,
        part("cow_head"),
        sides=12,
        exponent=2.6,
        up=c,
    )
    meshes = [head]
    for side in (-1.0, 1.0):
        direction = side * b - 0.35 * a - 0.25 * c
        direction /= np.linalg.norm(direction)
        root = poll + side * 0.085 * sc * b + 0.02 * sc * a - 0.03 * sc * c
        ear = superquadric((0.045 * sc, 0.012 * sc, 0.09 * sc), (0.8, 1.0), part("cow_ear"), rings=8, sides=8)
        turn = rotation_between([0.0, 0.0, 1.0], direction)
        meshes.append(ear.transformed(turn, root + 0.08 * sc * direction))
        if shape.horns:
            p0 = poll + side * 0.06 * sc * b + 0.03 * sc * a
            p1 = p0 + side * 0.07 * sc * b + 0.03 * sc * c
            p2 = p1 + side * 0.03 * sc * b + 0.06 * sc * c - 0.02 * sc * a
            meshes.append(tube([p0, p1, p2], 0.018 * sc, part("cow_horn"), sides=6, max_step_m=0.04))
    return meshes


def body_meshes(shape: CowShape, shoulder: np.ndarray, yaw_deg: float, floor_z: float, part: Part) -> list[Mesh]:
    """Body and legs (``cow_body``, ``cow_leg``) behind ``shoulder`` (W), the body turned by ``yaw_deg`` about z,
    legs down to ``floor_z``."""
    turn = rotation_xyz(0.0, 0.0, math.radians(yaw_deg))
    bx, by, bz = shape.body
    centre = shoulder + turn @ np.array([0.0, 0.8 * by, -0.12 * shape.scale])
    body = superquadric(shape.body, shape.body_exponents, part("cow_body"), rings=12, sides=16)
    meshes = [body.transformed(turn, centre)]
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            top = centre + turn @ np.array([sx * 0.6 * bx, sy * 0.65 * by, -0.5 * bz])
            if top[2] - floor_z > 0.1:
                spine = np.linspace(top, [top[0], top[1], floor_z], 6)
                radius = np.linspace(0.075, 0.045, 6) * shape.scale
                meshes.append(loft(spine, radius, radius, part("cow_leg"), sides=8))
    return meshes


def neck_mesh(shape: CowShape, poll: np.ndarray, frame: np.ndarray, shoulder: np.ndarray, part: Part) -> Mesh:
    """The neck (``cow_neck``): from inside the head behind the eyes, curving up to the shoulder (W)."""
    a, c = frame[:, 0], frame[:, 2]
    start = poll + 0.12 * shape.head_length * a - 0.08 * shape.scale * c
    mid = (start + shoulder) / 2 + np.array([0.0, 0.0, 0.08 * shape.scale])
    t = np.linspace(0.0, 1.0, 10)[:, None]
    spine = (1 - t) ** 2 * start + 2 * t * (1 - t) * mid + t**2 * shoulder  # quadratic Bezier
    if np.linalg.norm(spine[-1] - spine[0]) < 0.05:
        spine = np.linspace(start, start + np.array([0.0, 0.2, 0.05]), 10)
    grow = t[:, 0] ** 0.7
    width = shape.neck_width * (0.65 + 0.45 * grow)
    height = shape.neck_height * (0.6 + 0.5 * grow)
    return loft(spine, width, height, part("cow_neck"), sides=12, exponent=2.2, up=[0.0, 0.0, 1.0])


def cow_mesh(
    shape: CowShape,
    poll: np.ndarray,
    frame: np.ndarray,
    shoulder: np.ndarray,
    body_yaw_deg: float,
    floor_z: float,
    part: Part,
) -> tuple[Mesh, Mesh]:
    """(head and neck, body and legs) of one cow, W."""
    front = merge([*head_meshes(shape, poll, frame, part), neck_mesh(shape, poll, frame, shoulder, part)])
    return front, merge(body_meshes(shape, shoulder, body_yaw_deg, floor_z, part))
