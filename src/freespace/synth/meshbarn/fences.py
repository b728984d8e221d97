"""Feed-fence designs as triangle meshes: diagonal headlocks, cable fences, welded mesh panels, wooden boards,
tubular gates.

Each design is built in the *fence frame* L (metres): x along the fence, y the depth behind the front face
(into the pen, >= 0 for every part), z up along the face from the alley floor. A leaning fence is L turned
about x (:func:`lean_rotation`); every part lies in ``0 <= y <= back_m`` and the front face is ``y = 0``
exactly (the builder shifts the parts so that the frontmost one touches it).

Besides its meshes a design says where a neck can pass: :class:`Opening` trapezoids in the face.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from freespace.synth.meshbarn.mesh import Mesh, box, merge, tube

#: The designs, in the order the scene generator knows them.
FENCE_DESIGNS: tuple[str, ...] = ("diagonal_headlock", "cable", "mesh_panel", "boards", "gate")


@dataclass(frozen=True)
class Opening:
    """A gap in the fence a neck centre can pass through: for heights ``z0 <= z <= z1`` (metres), x from
    ``left(z)`` to ``right(z)``, each linear in z between its values at z0 and z1 (already inset by the bars)."""

    z0: float
    z1: float
    left0: float
    left1: float
    right0: float
    right1: float

    def span(self, z: float) -> tuple[float, float]:
        t = (z - self.z0) / (self.z1 - self.z0) if self.z1 > self.z0 else 0.0
        return self.left0 + t * (self.left1 - self.left0), self.right0 + t * (self.right1 - self.right0)


@dataclass(frozen=True)
class FenceBuild:
    """A built fence: its mesh (fence frame L), depth ``back_m``, lean, openings and JSON-ready facts."""

    mesh: Mesh
    back_m: float
    lean_deg: float
    openings: tuple[Opening, ...]
    facts: dict[str, Any]


def lean_rotation(lean_deg: float) -> np.ndarray:
    """(3, 3) rotation from L to the world frame (x along, y into the pen, z up): the face's up direction
    tilts toward the alley (-y) by ``lean_deg``; L's y (the face normal) tilts up by as much."""
    a = math.radians(lean_deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])


Part = Callable[[str], int]


def _at(phase: float, step: float, x_lo: float, x_hi: float) -> list[float]:
    """``phase + k step`` for every k with the value in [x_lo, x_hi]."""
    first, last = math.ceil((x_lo - phase) / step), math.floor((x_hi - phase) / step)
    return [phase + k * step for k in range(first, last + 1)]


def _beam(centre: tuple[float, float, float], half: tuple[float, float, float], part: int) -> Mesh:
    m = box(half, part)
    return Mesh(m.vertices + np.asarray(centre), m.faces, m.parts)


def _headlock(rng: np.random.Generator, x_lo: float, x_hi: float, part: Part) -> tuple[list[Mesh], list[Opening], dict]:
    r_rail, r_bar = rng.uniform(0.024, 0.032), rng.uniform(0.016, 0.023)
    z_b, z_t = rng.uniform(0.32, 0.52), rng.uniform(1.12, 1.35)
    stall, w_b, w_t = rng.uniform(0.60, 0.76), rng.uniform(0.12, 0.17), rng.uniform(0.28, 0.38)
    phase = rng.uniform(0.0, stall)
    every = int(rng.integers(2, 5))
    post = rng.uniform(0.08, 0.11)
    meshes = [tube([(x_lo, r_rail, z), (x_hi, r_rail, z)], r_rail, part("rail"), max_step_m=0.3) for z in (z_b, z_t)]
    openings = []
    lo, hi = z_b + 0.35 * (z_t - z_b), z_t - 0.12  # heights a neck passes at: where the opening is wide

    def width(z: float) -> float:
        return w_b + (w_t - w_b) * (z - z_b) / (z_t - z_b)

    inset = r_bar + 0.05
    for x in _at(phase, stall, x_lo - stall, x_hi + stall):
        meshes.append(tube([(x, r_rail, z_b), (x, r_rail, z_t)], r_bar, part("bar")))
        meshes.append(tube([(x + w_b, r_rail, z_b), (x + w_t, r_rail, z_t)], r_bar, part("bar")))
        filler = x + (w_t + stall) / 2
        meshes.append(tube([(filler, r_rail, z_b), (filler, r_rail, z_t)], r_bar, part("bar")))
        if round((x - phase) / stall) % every == 0:
            centre = (filler, 2 * r_rail + post / 2, (z_t + 0.12 - 0.1) / 2)
            meshes.append(_beam(centre, (post / 2, post / 2, (z_t + 0.22) / 2), part("post")))
        openings.append(Opening(lo, hi, x + inset, x + inset, x + width(lo) - inset, x + width(hi) - inset))
    facts = {"stall_m": stall, "rail_heights_m": [z_b, z_t], "opening_m": [w_b, w_t]}
    return meshes, openings, facts


def _cable(rng: np.random.Generator, x_lo: float, x_hi: float, part: Part) -> tuple[list[Mesh], list[Opening], dict]:
    n = int(rng.integers(3, 5))
    heights = np.linspace(rng.uniform(0.2, 0.35), rng.uniform(1.2, 1.4), n) + rng.uniform(-0.04, 0.04, n)
    r_c = rng.uniform(0.005, 0.009)
    spacing, phase = rng.uniform(2.0, 3.2), rng.uniform(0.0, 3.2)
    round_posts = bool(rng.random() < 0.5)
    r_post = rng.uniform(0.04, 0.06)
    sag = rng.uniform(0.0, 0.04)
    posts = _at(phase, spacing, x_lo - spacing, x_hi + spacing)
    meshes = []
    top = float(heights[-1]) + 0.1
    for x in posts:
        if round_posts:
            meshes.append(
                tube([(x, 2 * r_c + r_post, -0.1), (x, 2 * r_c + r_post, top)], r_post, part("post"), sides=10)
            )
        else:
            meshes.append(_beam((x, 2 * r_c + 0.05, (top - 0.1) / 2), (0.05, 0.05, (top + 0.1) / 2), part("post")))
    xs = np.linspace(0.0, 1.0, 13)
    for a, b in itertools.pairwise(posts):
        for h in heights:
            px = a + (b - a) * xs
            pz = h - sag * (1 - (2 * xs - 1) ** 2)  # parabolic sag between two posts
            meshes.append(tube(np.stack([px, np.full_like(px, r_c), pz], 1), r_c, part("cable"), sides=6))
    openings = []
    gaps = np.diff(heights)
    i = int(np.argmax(gaps))
    lo, hi = float(heights[i]) + 0.13, float(heights[i + 1]) - 0.13 - sag
    if hi > lo:
        for a, b in itertools.pairwise(posts):
            openings.append(Opening(lo, hi, a + 0.3, a + 0.3, b - 0.3, b - 0.3))
    facts = {"cable_heights_m": heights.tolist(), "post_spacing_m": spacing, "sag_m": sag}
    return meshes, openings, facts


def _mesh_panel(
    rng: np.random.Generator, x_lo: float, x_hi: float, part: Part
) -> tuple[list[Mesh], list[Opening], dict]:
    spacing, phase = rng.uniform(2.2, 3.0), rng.uniform(0.0, 3.0)
    z0, z1 = rng.uniform(0.05, 0.2), rng.uniform(0.5, 0.8)
    r_f, r_w = rng.uniform(0.015, 0.02), rng.uniform(0.0025, 0.004)
    cell_x, cell_z = rng.uniform(0.08, 0.15), rng.uniform(0.08, 0.2)
    z_n, r_n = rng.uniform(1.05, 1.3), rng.uniform(0.03, 0.045)
    y = max(r_f, r_n)  # the plane of the mesh and frames
    posts = _at(phase, spacing, x_lo - spacing, x_hi + spacing)
    meshes = [tube([(x_lo, y, z_n), (x_hi, y, z_n)], r_n, part("rail"), max_step_m=0.3)]
    for x in posts:
        meshes.append(_beam((x, 2 * y + 0.045, (z_n + 0.1 - 0.1) / 2), (0.045, 0.045, (z_n + 0.2) / 2), part("post")))
    for a, b in itertools.pairwise(posts):
        a, b = a + 0.06, b - 0.06
        frame = [(a, y, z0), (b, y, z0), (b, y, z1), (a, y, z1), (a, y, z0)]
        meshes.append(tube(frame, r_f, part("rail"), max_step_m=0.3))
        for x in np.arange(a + cell_x, b - 0.02, cell_x):
            meshes.append(tube([(x, y, z0), (x, y, z1)], r_w, part("mesh"), sides=6, max_step_m=0.1))
        for z in np.arange(z0 + cell_z, z1 - 0.02, cell_z):
            meshes.append(tube([(a, y, z), (b, y, z)], r_w, part("mesh"), sides=6, max_step_m=0.1))
    lo, hi = z1 + 0.13, z_n - 0.13
    openings = [Opening(lo, hi, a + 0.3, a + 0.3, b - 0.3, b - 0.3) for a, b in itertools.pairwise(posts)]
    facts = {"panel_m": [z0, z1], "mesh_cell_m": [cell_x, cell_z], "neck_rail_m": z_n}
    return meshes, openings if hi > lo else [], facts


def _boards(rng: np.random.Generator, x_lo: float, x_hi: float, part: Part) -> tuple[list[Mesh], list[Opening], dict]:
    spacing, phase = rng.uniform(1.6, 2.6), rng.uniform(0.0, 2.6)
    post = rng.uniform(0.1, 0.16)
    thick = rng.uniform(0.03, 0.05)
    z = rng.uniform(0.0, 0.1)
    meshes = []
    for _ in range(int(rng.integers(2, 4))):
        h = rng.uniform(0.14, 0.22)
        meshes.append(
            _beam(((x_lo + x_hi) / 2, thick / 2, z + h / 2), ((x_hi - x_lo) / 2, thick / 2, h / 2), part("board"))
        )
        z += h + rng.uniform(0.005, 0.04)
    top_board = z
    z_n = rng.uniform(1.0, 1.25)
    steel = bool(rng.random() < 0.4)
    if steel:
        r = rng.uniform(0.03, 0.045)
        meshes.append(tube([(x_lo, r, z_n), (x_hi, r, z_n)], r, part("rail"), max_step_m=0.3))
        beam_half = r
    else:
        beam_half = rng.uniform(0.04, 0.06)
        meshes.append(
            _beam(((x_lo + x_hi) / 2, beam_half, z_n), ((x_hi - x_lo) / 2, beam_half, beam_half), part("board"))
        )
    posts = _at(phase, spacing, x_lo - spacing, x_hi + spacing)
    depth0 = max(thick, 2 * beam_half)
    for x in posts:
        meshes.append(
            _beam(
                (x, depth0 + post / 2, (z_n + 0.15 - 0.05) / 2),
                (post / 2, post / 2, (z_n + 0.2) / 2),
                part("wood_post"),
            )
        )
    lo, hi = top_board + 0.13, z_n - beam_half - 0.13
    openings = [
        Opening(lo, hi, a + post / 2 + 0.25, a + post / 2 + 0.25, b - post / 2 - 0.25, b - post / 2 - 0.25)
        for a, b in itertools.pairwise(posts)
    ]
    facts = {"top_board_m": top_board, "neck_rail_m": z_n, "steel_rail": steel}
    return meshes, openings if hi > lo else [], facts


def _gate(rng: np.random.Generator, x_lo: float, x_hi: float, part: Part) -> tuple[list[Mesh], list[Opening], dict]:
    r = rng.uniform(0.02, 0.03)
    width, phase = rng.uniform(2.5, 4.0), rng.uniform(0.0, 4.0)
    z0 = rng.uniform(0.1, 0.25)
    rails = [z0, z0 + rng.uniform(0.2, 0.3)]
    gap_lo = rails[-1]
    rails.append(gap_lo + rng.uniform(0.4, 0.52))
    gap_hi = rails[-1]
    while rails[-1] < 1.1:
        rails.append(rails[-1] + rng.uniform(0.15, 0.3))
    stay = rng.uniform(0.55, 0.9)
    r_hinge = rng.uniform(0.05, 0.07)
    ends = _at(phase, width, x_lo - width, x_hi + width)
    meshes, openings = [], []
    for x in ends:
        meshes.append(tube([(x, r_hinge, -0.1), (x, r_hinge, rails[-1] + 0.15)], r_hinge, part("post"), sides=10))
    for a, b in itertools.pairwise(ends):
        a, b = a + r_hinge + 0.03, b - r_hinge - 0.03
        frame = [(a, r_hinge, rails[0]), (b, r_hinge, rails[0]), (b, r_hinge, rails[-1]), (a, r_hinge, rails[-1])]
        meshes.append(tube([*frame, frame[0]], r, part("gate"), max_step_m=0.3))
        for z in rails[1:-1]:
            meshes.append(tube([(a, r_hinge, z), (b, r_hinge, z)], r, part("gate"), max_step_m=0.3))
        n = max(1, round((b - a) / stay))
        xs = np.linspace(a, b, n + 1)
        for x in xs[1:-1]:
            meshes.append(tube([(x, r_hinge, rails[0]), (x, r_hinge, rails[-1])], r * 0.8, part("gate")))
        brace = r_hinge + 2 * r
        meshes.append(tube([(a, brace, rails[0]), (xs[1], brace, gap_lo)], r * 0.8, part("gate")))
        for left, right in itertools.pairwise(xs):
            if right - left > 0.5:
                openings.append(Opening(gap_lo + 0.13, gap_hi - 0.13, left + 0.2, left + 0.2, right - 0.2, right - 0.2))
    facts = {"gate_width_m": width, "rail_heights_m": rails, "head_gap_m": [gap_lo, gap_hi]}
    return meshes, openings, facts


_DESIGNS = {
    "diagonal_headlock": _headlock,
    "cable": _cable,
    "mesh_panel": _mesh_panel,
    "boards": _boards,
    "gate": _gate,
}


def build_fence(rng: np.random.Generator, design: str, x_lo: float, x_hi: float, part: Part) -> FenceBuild:
    """Draw and build a fence of ``design`` over ``x_lo <= x <= x_hi`` (metres, what the camera can see).

    ``part(name)`` gives the scene's part index of a part name. The diagonal headlock leans toward the alley
    in 40 % of draws (an inclined feed barrier, 3-12 degrees); the other designs stand upright.
    """
    meshes, openings, facts = _DESIGNS[design](rng, x_lo, x_hi, part)
    lean = float(rng.uniform(3.0, 12.0)) if design == "diagonal_headlock" and rng.random() < 0.4 else 0.0
    mesh = merge(meshes)
    front = float(mesh.vertices[:, 1].min())
    mesh = Mesh(mesh.vertices - np.array([0.0, front, 0.0]), mesh.faces, mesh.parts)  # frontmost part at y = 0
    back = float(mesh.vertices[:, 1].max())
    return FenceBuild(mesh, back, lean, tuple(openings), {"design": design, **facts})
