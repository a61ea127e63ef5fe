"""
rllab's Box2D mountain car (``rllab/envs/box2d/mountain_car_env.py``) as a Gymnasium environment.

The world described by rllab's ``mountain_car.xml.mako`` is a free rigid box (the "car", 0.4 m x 0.2 m,
density 5, i.e. 0.4 kg) resting on a static polyline (the track): 201 vertices
``(0.02 i, 1 + sin((i / 100 - 1/2) pi))`` for ``i = -100 .. 100``, i.e. ``y = 1 - cos(pi x / 2)`` sampled every
2 cm between the hill tops at ``x = -2`` and ``x = 2`` (height 2), with the valley floor at ``x = 0`` (height 0).
A force ``a`` in [-1, 1] N pushes the box along its own long axis; gravity is 10 m/s^2, so the car cannot climb
the right hill by pushing alone and has to rock.

Box2D is not used. :class:`MountainCarPhysics` is our own pure-Python rigid-body solver that reproduces what
Box2D 2.3 does with this world at rllab's 0.05 s step (8 velocity and 3 position iterations): box-versus-edge
contact manifolds by separating axes and clipping, with Box2D's 1 cm shape skins and its rules for the normals
allowed at the polyline's inner vertices; sequential impulses for non-penetration (inelastic, with the exact 2x2
block solve of two-point manifolds and warm starting) and Coulomb friction (coefficient ``sqrt(0.0005 * 0.2)``,
Box2D's mix of the car's friction and the track's default one); semi-implicit Euler integration with Box2D's
motion limits; Baumgarte position correction; Box2D's sleeping rule; and its continuous-collision pass (time of
impact by conservative advancement, then a sub-step from the impact), which matters here: when the car crosses
the valley fast, its corners would otherwise sink into the track and the car would lose the energy it needs to
reach the goal. The box rocks on its corners and bumps over the polyline's vertices, losing energy as it does;
that dissipation is what makes the thesis's returns (about -416 for a zero policy, about -60 for the best
policies) come out as they do.

Observation: ``(x, x_dot)`` of the box centre (float32). Action: force in N, clipped to [-1, 1].
Reward: ``-1 + y`` with ``y`` the height of the box centre, after the step (about -0.83 per step at rest in the
valley). Termination: ``x >= 0.6`` (the goal, on the right slope) or ``|x| >= 2``. Reset: the box is put back at
``(0, 0.05)``, level and not rotating (sunk 5 cm into the track floor, exactly as rllab's model places it; the
contact solver lifts it out during the first step), with a horizontal speed drawn uniformly from [-1, 1] m/s.
Use ``max_episode_steps=500`` (the registered default) for the thesis's horizon.

Deliberate differences from rllab (see also ``docs/tasks.md``):

* no Box2D: our solver follows Box2D's algorithm but not its every detail (double instead of single precision,
  contacts visited in edge order rather than in the order Box2D created them, impacts searched only on the edges
  that sampled distances along the motion flag as reachable); trajectories match Box2D's to ~1e-3 for the first
  seconds, after which the (chaotic) bouncing drifts apart, and the statistics match: see ``docs/tasks.md``;
* contact caches (warm-start impulses) and the sleep timer are cleared on ``reset`` (rllab kept its Box2D world,
  and so these caches, across episodes);
* no observation/action noise options and no ``position_only`` option (rllab's defaults were off), and no
  ``noise`` template option (rllab's randomised track width).
"""

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_po2pe.envs import _box2d_constants as b2c

_RELATIVE_TOL = 0.98  # hysteresis of Box2D's choice between the edge and the polygon separating axis
_ABSOLUTE_TOL = 0.001


class MountainCarPhysics:
    """
    Rigid box on a static polyline under gravity, stepped the way Box2D 2.3 steps it.

    All state is kept in Python floats: with a handful of contacts, plain float arithmetic is several times
    faster than small numpy arrays.

    :param track_width: horizontal extent of the track (rllab: 4 m; its ``noise`` template option perturbed it)
    :param dt: world time step (s)
    :param velocity_iterations: sequential-impulse iterations per step (Box2D / rllab: 8)
    :param position_iterations: position-correction iterations per step (Box2D / rllab: 3)
    """

    half_width = 0.2
    half_height = 0.1
    density = 5.0
    car_friction = 0.0005
    track_friction = 0.2  # Box2D's default fixture friction; rllab's XML gives the track none
    track_segments = 200

    def __init__(
        self,
        track_width: float = 4.0,
        dt: float = 0.05,
        velocity_iterations: int = 8,
        position_iterations: int = 3,
    ) -> None:
        self.dt = dt
        self.velocity_iterations = velocity_iterations
        self.position_iterations = position_iterations
        hx, hy = self.half_width, self.half_height
        self.mass = self.density * 4.0 * hx * hy
        self.inertia = self.mass * (hx * hx + hy * hy) / 3.0
        self.inv_mass = 1.0 / self.mass
        self.inv_inertia = 1.0 / self.inertia
        self.friction = math.sqrt(self.car_friction * self.track_friction)
        self.radius = 2.0 * b2c.POLYGON_RADIUS  # skin of the box plus skin of the edge
        self.sleep_steps = b2c.steps_to_sleep(dt)
        self._circumradius = math.hypot(hx, hy)
        self._toi_target = max(b2c.LINEAR_SLOP, self.radius - 3.0 * b2c.LINEAR_SLOP)
        self._sep_bound = 0.0
        self._clearance = 0.0
        # box in its own frame, counter-clockwise from the bottom-left corner (Box2D's SetAsBox order)
        self._local_vertices = ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        self._local_normals = ((0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0))
        self._build_track(track_width)
        self.continuous = True
        self.state = [0.0, 0.05, 0.0, 0.0, 0.0, 0.0]
        self.reset_caches()

    # ------------------------------------------------------------------ track
    def _build_track(self, width: float) -> None:
        m = self.track_segments // 2
        self.track_width = width
        self.track_x0 = -0.5 * width
        self.track_dx = 0.5 / m * width
        xs = [0.5 / m * i * width for i in range(-m, m + 1)]
        ys = [1.0 + math.sin((i / m - 0.5) * math.pi) for i in range(-m, m + 1)]
        self.track_vertices = list(zip(xs, ys, strict=True))
        count = len(xs) - 1
        normals = []
        directions = []
        for k in range(count):
            ex, ey = xs[k + 1] - xs[k], ys[k + 1] - ys[k]
            length = math.hypot(ex, ey)
            ex, ey = ex / length, ey / length
            directions.append((ex, ey))
            normals.append((-ey, ex))  # the car's side of the track (upwards)
        self.track_normals = normals
        self._track_x = np.array(xs)
        self._track_y = np.array(ys)
        self._normal_x = np.array([n[0] for n in normals])
        self._normal_y = np.array([n[1] for n in normals])
        # Admissible range of separating normals for each edge (Box2D's "ghost vertex" logic, seen from above):
        # where the track bends away from the car (a hill-top vertex), normals may tilt towards the neighbouring
        # edge's normal; where it bends towards the car (a valley vertex) they may not; at the open ends they may
        # tilt freely.
        upper, lower = [], []
        for k in range(count):
            nx, ny = normals[k]
            if k == 0:
                upper.append((-nx, -ny))
            else:
                (ax, ay), (bx, by) = directions[k - 1], directions[k]
                upper.append(normals[k - 1] if ax * by - ay * bx < 0.0 else normals[k])
            if k == count - 1:
                lower.append((-nx, -ny))
            else:
                (ax, ay), (bx, by) = directions[k], directions[k + 1]
                lower.append(normals[k + 1] if ax * by - ay * bx <= 0.0 else normals[k])
        self.track_upper = upper
        self.track_lower = lower

    def track_height(self, x: float) -> float:
        """
        Height of the (piecewise linear) track at horizontal position ``x``.

        :param x: horizontal position (m)
        :return: track height (m)
        """
        k = min(max(int((x - self.track_x0) / self.track_dx), 0), self.track_segments - 1)
        (x1, y1), (x2, y2) = self.track_vertices[k], self.track_vertices[k + 1]
        return y1 + (y2 - y1) * (x - x1) / (x2 - x1)

    # ------------------------------------------------------------------ state
    def reset_caches(self) -> None:
        """Forget warm-start impulses and the sleep timer."""
        self._impulses: dict[int, list[tuple[tuple[int, ...], float, float]]] = {}
        self._rest_steps = 0

    def set_state(self, x: float, y: float, angle: float, vx: float, vy: float, omega: float) -> None:
        """
        Set the pose and velocity of the box (centre of mass, world frame).

        :param x: horizontal position (m)
        :param y: vertical position (m)
        :param angle: orientation (rad, counter-clockwise)
        :param vx: horizontal velocity (m/s)
        :param vy: vertical velocity (m/s)
        :param omega: angular velocity (rad/s)
        """
        self.state = [float(x), float(y), float(angle), float(vx), float(vy), float(omega)]

    # -------------------------------------------------------------- collision
    def _world_box(self, x: float, y: float, angle: float) -> tuple[list, list]:
        c, s = math.cos(angle), math.sin(angle)
        verts = [(x + c * lx - s * ly, y + s * lx + c * ly) for lx, ly in self._local_vertices]
        norms = [(c * nx - s * ny, s * nx + c * ny) for nx, ny in self._local_normals]
        return verts, norms

    @staticmethod
    def _clip(points: list, side_x: float, side_y: float, offset: float, plane_index: int) -> list:
        """Keep the part of a segment behind a plane (Box2D's clipping of the incident face)."""
        (p0, id0), (p1, id1) = points
        d0 = side_x * p0[0] + side_y * p0[1] - offset
        d1 = side_x * p1[0] + side_y * p1[1] - offset
        out = []
        if d0 <= 0.0:
            out.append((p0, id0))
        if d1 <= 0.0:
            out.append((p1, id1))
        if d0 * d1 < 0.0:
            t = d0 / (d0 - d1)
            point = (p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]))
            out.append((point, (plane_index, id0[1], 0, 1)))
        return out

    def _polygon_axis(self, k: int, verts: list, norms: list) -> tuple[float, int] | None:
        """
        Deepest admissible box-face axis against edge ``k``: ``(separation, face)`` (face -1 when none is admissible),
        or ``None`` when some face separates the two by more than the skins.
        """
        radius = self.radius
        (v1x, v1y), (v2x, v2y) = self.track_vertices[k], self.track_vertices[k + 1]
        nx, ny = self.track_normals[k]
        perp_x, perp_y = -ny, nx
        ux, uy = self.track_upper[k]
        lx, ly = self.track_lower[k]
        poly_index = -1
        poly_sep = -math.inf
        for i in range(4):
            mx, my = -norms[i][0], -norms[i][1]
            px, py = verts[i]
            sep = min(mx * (px - v1x) + my * (py - v1y), mx * (px - v2x) + my * (py - v2y))
            if sep > radius:
                self._sep_bound = sep
                return None
            if sep > self._sep_bound:
                self._sep_bound = sep
            # only normals within the range that the neighbouring edges allow (no catching on inner vertices)
            if mx * perp_x + my * perp_y >= 0.0:
                if (mx - ux) * nx + (my - uy) * ny < -b2c.ANGULAR_SLOP:
                    continue
            elif (mx - lx) * nx + (my - ly) * ny < -b2c.ANGULAR_SLOP:
                continue
            if sep > poly_sep:
                poly_sep, poly_index = sep, i
        return poly_sep, poly_index

    def _collide_edge(self, k: int, verts: list, norms: list) -> tuple | None:
        """
        Contact manifold between the box and track edge ``k``.

        :return: ``None`` or ``(kind, normal_or_face, plane_point_or_face_vertex, points)`` where ``kind`` is 0 when
            the edge is the reference face and 1 when a face of the box is, and ``points`` lists
            ``(point, feature_id)`` with ``point`` in the box frame (kind 0) or in the world (kind 1).
        """
        radius = self.radius
        v1 = self.track_vertices[k]
        v2 = self.track_vertices[k + 1]
        nx, ny = self.track_normals[k]
        (p0x, p0y), (p1x, p1y), (p2x, p2y), (p3x, p3y) = verts
        v1x, v1y = v1
        edge_sep = min(
            nx * (p0x - v1x) + ny * (p0y - v1y),
            nx * (p1x - v1x) + ny * (p1y - v1y),
            nx * (p2x - v1x) + ny * (p2y - v1y),
            nx * (p3x - v1x) + ny * (p3y - v1y),
        )
        self._sep_bound = edge_sep  # separations along axes bound the core distance from below
        if edge_sep > radius:
            return None
        poly = self._polygon_axis(k, verts, norms)
        if poly is None:
            return None
        poly_sep, poly_index = poly
        if poly_index >= 0 and poly_sep > _RELATIVE_TOL * edge_sep + _ABSOLUTE_TOL:
            # a face of the box is the reference face; the edge's end points are the incident points
            i1 = poly_index
            i2 = (i1 + 1) % 4
            ref_n = norms[i1]
            ref_v1, ref_v2 = verts[i1], verts[i2]
            incident = [(v1, (0, i1, 0, 1)), (v2, (0, i1, 0, 1))]
            kind = 1
        else:
            # the edge is the reference face; the box face most opposed to it is the incident face
            i1 = min(range(4), key=lambda i: nx * norms[i][0] + ny * norms[i][1])
            i2 = (i1 + 1) % 4
            ref_n = (nx, ny)
            ref_v1, ref_v2 = v2, v1  # the car is on the edge's back side in Box2D's winding
            incident = [(verts[i1], (0, i1, 1, 0)), (verts[i2], (0, i2, 1, 0))]
            kind = 0
        side_x, side_y = ref_n[1], -ref_n[0]
        clipped = self._clip(incident, side_x, side_y, side_x * ref_v1[0] + side_y * ref_v1[1], 1 if kind == 0 else i1)
        if len(clipped) < 2:
            return None
        clipped = self._clip(clipped, -side_x, -side_y, -side_x * ref_v2[0] - side_y * ref_v2[1], 0 if kind == 0 else i2)
        if len(clipped) < 2:
            return None
        points = []
        for (px, py), fid in clipped:
            if ref_n[0] * (px - ref_v1[0]) + ref_n[1] * (py - ref_v1[1]) <= radius:
                points.append(((px, py), fid))
        if not points:
            return None
        if kind == 0:
            return kind, ref_n, ref_v1, points
        return kind, i1, None, points

    # ------------------------------------------------------------------- step
    def _edge_range(self, xmin: float, xmax: float) -> range:
        """Track edges whose horizontal extent comes within the contact skin of ``[xmin, xmax]``."""
        k_lo = max(int((xmin - self.radius - self.track_x0) / self.track_dx) - 1, 0)
        k_hi = min(int((xmax + self.radius - self.track_x0) / self.track_dx) + 1, self.track_segments - 1)
        return range(k_hi, k_lo - 1, -1)  # newest broad-phase pairs first, as in Box2D's contact lists

    def _make_contact(self, k: int, x: float, y: float, angle: float, verts: list, norms: list) -> list | None:
        """
        Contact between the box (at the given pose) and edge ``k``, warm-started from the cached impulses.

        :return: ``None`` when the two are not touching, else ``[k, kind, ref, plane, world_points, cpoints, pos_data,
            nx, ny]`` where ``cpoints`` holds ``[point for the position solver, feature id, normal impulse,
            tangent impulse]`` per manifold point
        """
        manifold = self._collide_edge(k, verts, norms)
        if manifold is None:
            return None
        kind, ref, plane, pts = manifold
        cpoints = []
        if kind == 0:
            nx, ny = ref
            c, s = math.cos(angle), math.sin(angle)
            for (px, py), fid in pts:
                dx, dy = px - x, py - y
                cpoints.append([(c * dx + s * dy, -s * dx + c * dy), fid, 0.0, 0.0])
            pos_data = (0, (nx, ny), plane)
        else:
            nx, ny = -norms[ref][0], -norms[ref][1]  # from the track to the box
            for (px, py), fid in pts:
                cpoints.append([(px, py), (fid[1], fid[0], fid[3], fid[2]), 0.0, 0.0])
            pos_data = (1, self._local_normals[ref], self._local_vertices[ref])
        old = self._impulses.get(k, ())
        for point in cpoints:
            for key, ni, ti in old:
                if key == point[1]:
                    point[2], point[3] = ni, ti
                    break
        return [k, kind, ref, plane, pts, cpoints, pos_data, nx, ny]

    def _contacts_at(self, x: float, y: float, angle: float) -> list:
        """All touching contacts of the box at the given pose."""
        verts, norms = self._world_box(x, y, angle)
        contacts = []
        # the separating-axis test can only find contact points within sqrt(2) skins of the box
        limit = 1.5 * self.radius
        clearance = limit
        for k in self._edges_near(x, y, angle, limit):
            contact = self._make_contact(k, x, y, angle, verts, norms)
            clearance = min(clearance, self._sep_bound)
            if contact is not None:
                contacts.append(contact)
        self._clearance = clearance  # lower bound of the core distance between the box and the track
        return contacts

    def _velocity_constraints(self, contacts: list, x: float, y: float, angle: float, warm: bool, vel: list) -> list:
        """Effective masses of the contact points (and the warm start, applied to ``vel`` in place)."""
        radius_a = radius_b = b2c.POLYGON_RADIUS
        inv_m, inv_i = self.inv_mass, self.inv_inertia
        verts, norms = self._world_box(x, y, angle)
        constraints = []
        for _k, kind, ref, plane, pts, cpoints, _pos, nx, ny in contacts:
            tx, ty = ny, -nx
            cons = []
            for j, ((px, py), _fid) in enumerate(pts):
                if kind == 0:
                    sep = nx * (px - plane[0]) + ny * (py - plane[1])
                    ax_, ay_ = px + (radius_a - sep) * nx, py + (radius_a - sep) * ny
                    bx_, by_ = px - radius_b * nx, py - radius_b * ny
                else:
                    fx, fy = norms[ref]
                    fvx, fvy = verts[ref]
                    sep = fx * (px - fvx) + fy * (py - fvy)
                    bx_, by_ = px + (radius_b - sep) * fx, py + (radius_b - sep) * fy
                    ax_, ay_ = px - radius_a * fx, py - radius_a * fy
                rx, ry = 0.5 * (ax_ + bx_) - x, 0.5 * (ay_ + by_) - y
                rn = rx * ny - ry * nx
                rt = rx * ty - ry * tx
                point = cpoints[j]
                if not warm:
                    point[2] = point[3] = 0.0
                cons.append([rx, ry, rn, rt, 1.0 / (inv_m + inv_i * rn * rn), 1.0 / (inv_m + inv_i * rt * rt), point])
            block = None
            if len(cons) == 2:
                rn1, rn2 = cons[0][2], cons[1][2]
                k11 = inv_m + inv_i * rn1 * rn1
                k22 = inv_m + inv_i * rn2 * rn2
                k12 = inv_m + inv_i * rn1 * rn2
                det = k11 * k22 - k12 * k12
                if k11 * k11 < 1000.0 * det:
                    block = (k11, k12, k22, k22 / det, -k12 / det, k11 / det)
                else:
                    cons = cons[:1]  # nearly redundant points: Box2D solves the first one only
            if warm:
                for rx, ry, _rn, _rt, _nm, _tm, point in cons:
                    px_, py_ = point[2] * nx + point[3] * tx, point[2] * ny + point[3] * ty
                    vel[0] += inv_m * px_
                    vel[1] += inv_m * py_
                    vel[2] += inv_i * (rx * py_ - ry * px_)
            constraints.append((nx, ny, tx, ty, cons, block))
        return constraints

    def _solve_velocities(self, constraints: list, vel: list) -> None:
        """Sequential impulses: friction (clamped by the normal impulse), then non-penetration."""
        inv_m, inv_i = self.inv_mass, self.inv_inertia
        friction = self.friction
        vx, vy, w = vel
        for _ in range(self.velocity_iterations):
            before = (vx, vy, w)
            for nx, ny, tx, ty, cons, block in constraints:
                for con in cons:
                    rx, ry, _rn, _rt, _nm, tangent_mass, point = con
                    lam = -tangent_mass * ((vx - w * ry) * tx + (vy + w * rx) * ty)
                    max_f = friction * point[2]
                    new = min(max(point[3] + lam, -max_f), max_f)
                    lam = new - point[3]
                    point[3] = new
                    vx += inv_m * lam * tx
                    vy += inv_m * lam * ty
                    w += inv_i * lam * (rx * ty - ry * tx)
                if block is None:
                    for con in cons:
                        rx, ry, _rn, _rt, normal_mass, _tm, point = con
                        lam = -normal_mass * ((vx - w * ry) * nx + (vy + w * rx) * ny)
                        new = max(point[2] + lam, 0.0)
                        lam = new - point[2]
                        point[2] = new
                        vx += inv_m * lam * nx
                        vy += inv_m * lam * ny
                        w += inv_i * lam * (rx * ny - ry * nx)
                else:
                    vx, vy, w = self._solve_block(cons, block, nx, ny, vx, vy, w)
            if before == (vx, vy, w):
                break  # a sweep that changed nothing: the remaining ones would not either
        vel[0], vel[1], vel[2] = vx, vy, w

    def _solve_block(self, cons: list, block: tuple, nx: float, ny: float, vx: float, vy: float, w: float) -> tuple:
        """Solve the two normal impulses of a two-point manifold exactly (Box2D's block solver)."""
        inv_m, inv_i = self.inv_mass, self.inv_inertia
        c1, c2 = cons
        k11, k12, k22, i11, i12, i22 = block
        a1, a2 = c1[6][2], c2[6][2]
        vn1 = (vx - w * c1[1]) * nx + (vy + w * c1[0]) * ny
        vn2 = (vx - w * c2[1]) * nx + (vy + w * c2[0]) * ny
        b1 = vn1 - (k11 * a1 + k12 * a2)
        b2 = vn2 - (k12 * a1 + k22 * a2)
        x1 = -(i11 * b1 + i12 * b2)
        x2 = -(i12 * b1 + i22 * b2)
        if not (x1 >= 0.0 and x2 >= 0.0):
            x1, x2 = -c1[4] * b1, 0.0
            if not (x1 >= 0.0 and k12 * x1 + b2 >= 0.0):
                x1, x2 = 0.0, -c2[4] * b2
                if not (x2 >= 0.0 and k12 * x2 + b1 >= 0.0):
                    x1 = x2 = 0.0
                    if not (b1 >= 0.0 and b2 >= 0.0):
                        return vx, vy, w
        d1, d2 = x1 - a1, x2 - a2
        p1x, p1y, p2x, p2y = d1 * nx, d1 * ny, d2 * nx, d2 * ny
        vx += inv_m * (p1x + p2x)
        vy += inv_m * (p1y + p2y)
        w += inv_i * (c1[0] * p1y - c1[1] * p1x + c2[0] * p2y - c2[1] * p2x)
        c1[6][2], c2[6][2] = x1, x2
        return vx, vy, w

    def _solve_positions(self, contacts: list, pose: list, baumgarte: float, iterations: int, tolerance: float) -> bool:
        """Non-linear Gauss-Seidel push-out of penetrating contact points; updates ``pose`` in place."""
        inv_m, inv_i = self.inv_mass, self.inv_inertia
        x, y, angle = pose
        solved = False
        for _ in range(iterations):
            min_sep = 0.0
            for contact in contacts:
                kind, (lnx, lny), lp = contact[6]
                for point in contact[5]:
                    c, s = math.cos(angle), math.sin(angle)
                    if kind == 0:
                        nx, ny = lnx, lny
                        qx, qy = point[0]
                        px = x + c * qx - s * qy
                        py = y + s * qx + c * qy
                        sep = (px - lp[0]) * nx + (py - lp[1]) * ny - 2.0 * b2c.POLYGON_RADIUS
                    else:
                        fnx, fny = c * lnx - s * lny, s * lnx + c * lny
                        fpx = x + c * lp[0] - s * lp[1]
                        fpy = y + s * lp[0] + c * lp[1]
                        px, py = point[0]
                        sep = (px - fpx) * fnx + (py - fpy) * fny - 2.0 * b2c.POLYGON_RADIUS
                        nx, ny = -fnx, -fny
                    min_sep = min(min_sep, sep)
                    corr = min(max(baumgarte * (sep + b2c.LINEAR_SLOP), -b2c.MAX_LINEAR_CORRECTION), 0.0)
                    rx, ry = px - x, py - y
                    rn = rx * ny - ry * nx
                    kk = inv_m + inv_i * rn * rn
                    imp = -corr / kk if kk > 0.0 else 0.0
                    x += inv_m * imp * nx
                    y += inv_m * imp * ny
                    angle += inv_i * imp * rn
            if min_sep >= tolerance:
                solved = True
                break
        pose[0], pose[1], pose[2] = x, y, angle
        return solved

    def _integrate(self, h: float, pose: list, vel: list) -> None:
        """Drift with Box2D's per-step motion limits."""
        vx, vy, w = vel
        t2 = (h * vx) ** 2 + (h * vy) ** 2
        if t2 > b2c.MAX_TRANSLATION * b2c.MAX_TRANSLATION:
            ratio = b2c.MAX_TRANSLATION / math.sqrt(t2)
            vx, vy = vx * ratio, vy * ratio
        if (h * w) ** 2 > b2c.MAX_ROTATION * b2c.MAX_ROTATION:
            w *= b2c.MAX_ROTATION / abs(h * w)
        pose[0] += h * vx
        pose[1] += h * vy
        pose[2] += h * w
        vel[0], vel[1], vel[2] = vx, vy, w

    def _store(self, contacts: list) -> None:
        for contact in contacts:
            self._impulses[contact[0]] = [(p[1], p[2], p[3]) for p in contact[5]]

    def step(self, force: float) -> None:
        """
        Advance the world by one time step with ``force`` (N) pushing the box along its long axis.

        :param force: force along the box's local x axis, applied at its centre
        """
        x, y, angle, vx, vy, w = self.state
        dt = self.dt
        inv_m = self.inv_mass
        # 1) contact manifolds at the current pose, warm-started from the previous step's impulses
        contacts = self._contacts_at(x, y, angle)
        self._impulses = {}
        # 2) integrate velocities (gravity, push)
        c, s = math.cos(angle), math.sin(angle)
        vel = [vx + dt * inv_m * force * c, vy + dt * (-b2c.GRAVITY + inv_m * force * s), w]
        # 3) sequential impulses
        constraints = self._velocity_constraints(contacts, x, y, angle, True, vel)
        self._solve_velocities(constraints, vel)
        self._store(contacts)
        # 4) drift, then push penetrating points out
        start = (x, y, angle)
        pose = [x, y, angle]
        self._integrate(dt, pose, vel)
        solved = self._solve_positions(contacts, pose, b2c.BAUMGARTE, self.position_iterations, -3.0 * b2c.LINEAR_SLOP)
        # 5) Box2D's sleeping rule
        lin_tol, ang_tol = b2c.LINEAR_SLEEP_TOLERANCE, b2c.ANGULAR_SLEEP_TOLERANCE
        awake = True
        if vel[0] ** 2 + vel[1] ** 2 > lin_tol * lin_tol or vel[2] ** 2 > ang_tol * ang_tol:
            self._rest_steps = 0
        else:
            self._rest_steps += 1
            if self._rest_steps >= self.sleep_steps and solved:
                vel = [0.0, 0.0, 0.0]
                self._rest_steps = 0
                awake = False
        # 6) continuous collision: catch corners that would tunnel into the track during the step
        if awake and self.continuous:
            # cheap exit: nothing can come within the impact target if the box moved less than its clearance
            motion = math.hypot(pose[0] - x, pose[1] - y) + self._circumradius * abs(pose[2] - angle)
            if self._clearance - motion <= self._toi_target + 0.25 * b2c.LINEAR_SLOP:
                self._solve_toi(start, pose, vel)
        self.state = [pose[0], pose[1], pose[2], vel[0], vel[1], vel[2]]

    # ----------------------------------------------------- continuous collision
    def _closest(self, k: int, x: float, y: float, angle: float) -> tuple:
        """
        Distance between the box's core (no skin) and edge ``k`` with the witness features.

        :return: ``(distance, kind, index_a, index_b)`` with ``kind`` 0 (two vertices), 1 (box vertex ``index_b``
            against the edge's interior) or 2 (edge vertex ``index_a`` against the interior of box face ``index_b``);
            ``distance`` is 0 when the two overlap
        """
        hx, hy = self.half_width, self.half_height
        c, s = math.cos(angle), math.sin(angle)
        ends = (self.track_vertices[k], self.track_vertices[k + 1])
        local = []
        for px, py in ends:
            dx, dy = px - x, py - y
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            if abs(lx) < hx and abs(ly) < hy:
                return 0.0, 0, 0, 0
            local.append((lx, ly))
        (ax, ay), (bx, by) = local
        ex, ey = bx - ax, by - ay
        ee = ex * ex + ey * ey
        best = (math.inf, 0, 0, 0)
        lverts = self._local_vertices
        # box vertices against the segment
        sides = []
        for i, (vx, vy) in enumerate(lverts):
            u = ((vx - ax) * ex + (vy - ay) * ey) / ee
            side = ex * (vy - ay) - ey * (vx - ax)
            sides.append(side)
            if u <= 0.0:
                d, kind, ia = math.hypot(vx - ax, vy - ay), 0, 0
            elif u >= 1.0:
                d, kind, ia = math.hypot(vx - bx, vy - by), 0, 1
            else:
                d, kind, ia = abs(side) / math.sqrt(ee), 1, -1
            if d < best[0]:
                best = (d, kind, ia, i)
        # the segment crosses the box when box vertices lie on both sides of it and it spans the box
        if min(sides) < 0.0 < max(sides):
            for i in range(4):
                (p1x, p1y), (p2x, p2y) = lverts[i], lverts[(i + 1) % 4]
                d1 = (p1x - ax) * ey - (p1y - ay) * ex
                d2 = (p2x - ax) * ey - (p2y - ay) * ex
                if d1 * d2 < 0.0:
                    t = d1 / (d1 - d2)
                    qx, qy = p1x + t * (p2x - p1x), p1y + t * (p2y - p1y)
                    u = ((qx - ax) * ex + (qy - ay) * ey) / ee
                    if 0.0 <= u <= 1.0:
                        return 0.0, 0, 0, 0
        # segment end points against the box faces
        for ia, (px, py) in enumerate(local):
            for f, (nx, ny) in enumerate(self._local_normals):
                vx, vy = lverts[f]
                dist = (px - vx) * nx + (py - vy) * ny
                if dist <= 0.0:
                    continue
                wx, wy = lverts[(f + 1) % 4]
                fx, fy = wx - vx, wy - vy
                u = ((px - vx) * fx + (py - vy) * fy) / (fx * fx + fy * fy)
                if 0.0 < u < 1.0 and dist < best[0]:
                    best = (dist, 2, ia, f)
        return best

    def _separation(self, k: int, axis: tuple, ia: int, ib: int, pose: tuple) -> float:
        """Separation along a fixed separating axis (Box2D's ``b2SeparationFunction.Evaluate``)."""
        kind, data = axis
        x, y, angle = pose
        c, s = math.cos(angle), math.sin(angle)
        if kind == 2:
            nlx, nly, plx, ply = data
            nx, ny = c * nlx - s * nly, s * nlx + c * nly
            bx, by = x + c * plx - s * ply, y + s * plx + c * ply
            ax_, ay_ = self.track_vertices[k + ia]
            return (ax_ - bx) * nx + (ay_ - by) * ny
        nx, ny, ax_, ay_ = data
        if kind == 0 and ia >= 0:
            ax_, ay_ = self.track_vertices[k + ia]
        lx, ly = self._local_vertices[ib]
        return (x + c * lx - s * ly - ax_) * nx + (y + s * lx + c * ly - ay_) * ny

    def _min_separation(self, k: int, axis: tuple, pose: tuple) -> tuple:
        """Deepest witness points along a separating axis (Box2D's ``FindMinSeparation``)."""
        kind, data = axis
        x, y, angle = pose
        c, s = math.cos(angle), math.sin(angle)
        if kind == 2:
            best = (math.inf, 0, -1)
            for ia in (0, 1):
                sep = self._separation(k, axis, ia, -1, pose)
                if sep < best[0]:
                    best = (sep, ia, -1)
            return best
        nx, ny, ax_, ay_ = data
        if kind == 0:  # the axis joins two vertices: the edge's support point may change too
            ax_, ay_ = max(self.track_vertices[k : k + 2], key=lambda p: p[0] * nx + p[1] * ny)
            ia = 0 if (ax_, ay_) == self.track_vertices[k] else 1
        else:
            ia = -1
        best = (math.inf, ia, 0)
        for ib, (lx, ly) in enumerate(self._local_vertices):
            sep = (x + c * lx - s * ly - ax_) * nx + (y + s * lx + c * ly - ay_) * ny
            if sep < best[0]:
                best = (sep, ia, ib)
        return best

    def _separating_axis(self, k: int, kind: int, ia: int, ib: int, pose: tuple) -> tuple:
        """Separating axis through the closest features (Box2D's ``b2SeparationFunction.Initialize``)."""
        if kind == 2:  # an edge vertex against a box face: the face's normal, moving with the box
            nlx, nly = self._local_normals[ib]
            (qx, qy), (rx, ry) = self._local_vertices[ib], self._local_vertices[(ib + 1) % 4]
            return 2, (nlx, nly, 0.5 * (qx + rx), 0.5 * (qy + ry))
        x, y, angle = pose
        c, s = math.cos(angle), math.sin(angle)
        (ex1, ey1), (ex2, ey2) = self.track_vertices[k], self.track_vertices[k + 1]
        lx, ly = self._local_vertices[ib]
        bx, by = x + c * lx - s * ly, y + s * lx + c * ly
        if kind == 1:  # a box vertex against the edge: the edge's normal, towards the box
            nx, ny = ey2 - ey1, -(ex2 - ex1)
            norm = math.hypot(nx, ny)
            nx, ny = nx / norm, ny / norm
            px, py = 0.5 * (ex1 + ex2), 0.5 * (ey1 + ey2)
            if (bx - px) * nx + (by - py) * ny < 0.0:
                nx, ny = -nx, -ny
            return 1, (nx, ny, px, py)
        px, py = self.track_vertices[k + ia]  # two vertices: the direction joining them
        nx, ny = bx - px, by - py
        norm = math.hypot(nx, ny)
        return 0, (nx / norm, ny / norm, px, py)

    def _time_of_impact(self, k: int, sweep: tuple) -> float | None:
        """
        First time in [0, 1] along the sweep at which the box's core comes within the target distance of edge ``k``
        (conservative advancement on separating axes, like Box2D's ``b2TimeOfImpact``).

        :return: the fraction of the sweep, or ``None`` when there is no impact (or the shapes already overlap)
        """
        target = max(b2c.LINEAR_SLOP, 2.0 * b2c.POLYGON_RADIUS - 3.0 * b2c.LINEAR_SLOP)
        tol = 0.25 * b2c.LINEAR_SLOP
        x0, y0, a0, x1, y1, a1 = sweep

        def pose_at(t: float) -> tuple:
            return (x0 + t * (x1 - x0), y0 + t * (y1 - y0), a0 + t * (a1 - a0))

        t1 = 0.0
        for _ in range(20):
            p1 = pose_at(t1)
            dist, kind, ia, ib = self._closest(k, *p1)
            if dist <= 0.0:
                return None
            if dist < target + tol:
                return t1
            axis = self._separating_axis(k, kind, ia, ib, p1)
            t2 = 1.0
            for _push in range(8):
                s2, ia, ib = self._min_separation(k, axis, pose_at(t2))
                if s2 > target + tol:
                    return None
                if s2 > target - tol:
                    t1 = t2
                    break
                s1 = self._separation(k, axis, ia, ib, pose_at(t1))
                if s1 < target - tol:
                    return None
                if s1 <= target + tol:
                    return t1
                lo, hi = t1, t2
                for it in range(50):
                    t = lo + (target - s1) * (hi - lo) / (s2 - s1) if it & 1 else 0.5 * (lo + hi)
                    sep = self._separation(k, axis, ia, ib, pose_at(t))
                    if abs(sep - target) < tol:
                        t2 = t
                        break
                    if sep > target:
                        lo, s1 = t, sep
                    else:
                        hi, s2 = t, sep
            else:
                continue
        return None

    def _local_track(self, k_lo: int, k_hi: int, x: np.ndarray, y: np.ndarray, angle: np.ndarray) -> tuple:
        """Track vertices ``k_lo .. k_hi + 1`` in the box frame of each of the given poses (arrays of poses)."""
        tx = self._track_x[k_lo : k_hi + 2]
        ty = self._track_y[k_lo : k_hi + 2]
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        dx, dy = tx[None, :] - x[:, None], ty[None, :] - y[:, None]
        return c * dx + s * dy, -s * dx + c * dy

    def _edges_near(self, x: float, y: float, angle: float, limit: float) -> list:
        """Edges whose distance to the box (a lower bound of it: the gap between bounding boxes in the box frame)
        is below ``limit``, newest broad-phase pair first."""
        verts, _ = self._world_box(x, y, angle)
        xs = [p[0] for p in verts]
        rng = self._edge_range(min(xs), max(xs))
        k_hi, k_lo = rng.start, rng.stop + 1
        lx, ly = self._local_track(k_lo, k_hi, np.array([x]), np.array([y]), np.array([angle]))
        lx, ly = lx[0], ly[0]
        hx, hy = self.half_width, self.half_height
        ax, bx, ay, by = lx[:-1], lx[1:], ly[:-1], ly[1:]
        gx = np.maximum(np.maximum(np.minimum(ax, bx) - hx, -hx - np.maximum(ax, bx)), 0.0)
        gy = np.maximum(np.maximum(np.minimum(ay, by) - hy, -hy - np.maximum(ay, by)), 0.0)
        near = np.nonzero(gx * gx + gy * gy < limit * limit)[0]
        return [int(k_lo + j) for j in near[::-1]]

    def _toi_screen(self, sweep: tuple) -> list:
        """
        Edges that the box's core comes within reach of during the sweep (sampled), for the exact impact search.

        Box2D reports an impact when the core distance falls to its 5 mm target during the sweep. The distance is
        sampled at a few instants of the sweep, with a margin covering the motion between samples; only the edges
        it flags go through :meth:`_time_of_impact`.

        :return: edge indices, newest broad-phase pair first
        """
        x0, y0, a0, x1, y1, a1 = sweep
        hx, hy = self.half_width, self.half_height
        samples = 17
        ts = np.linspace(0.0, 1.0, samples)
        xs_, ys_, as_ = x0 + ts * (x1 - x0), y0 + ts * (y1 - y0), a0 + ts * (a1 - a0)
        rho = math.hypot(hx, hy)
        motion = math.hypot(x1 - x0, y1 - y0) + rho * abs(a1 - a0)
        target = max(b2c.LINEAR_SLOP, 2.0 * b2c.POLYGON_RADIUS - 3.0 * b2c.LINEAR_SLOP)
        limit = target + 0.25 * b2c.LINEAR_SLOP + motion / (samples - 1) + 1e-4
        verts0, _ = self._world_box(x0, y0, a0)
        verts1, _ = self._world_box(x1, y1, a1)
        xs = [p[0] for p in verts0] + [p[0] for p in verts1]
        rng = self._edge_range(min(xs), max(xs))
        k_hi, k_lo = rng.start, rng.stop + 1
        lx, ly = self._local_track(k_lo, k_hi, xs_, ys_, as_)
        # quick reject: gap between the bounding boxes, in the box frame, at every sample
        ax, bx, ay, by = lx[:, :-1], lx[:, 1:], ly[:, :-1], ly[:, 1:]
        gx = np.maximum(np.maximum(np.minimum(ax, bx) - hx, -hx - np.maximum(ax, bx)), 0.0)
        gy = np.maximum(np.maximum(np.minimum(ay, by) - hy, -hy - np.maximum(ay, by)), 0.0)
        close = np.nonzero((gx * gx + gy * gy < limit * limit).any(axis=0))[0]
        if close.size == 0:
            return []
        ax, bx, ay, by = ax[:, close], bx[:, close], ay[:, close], by[:, close]
        # end points against the box
        d2 = np.minimum(
            np.maximum(np.abs(ax) - hx, 0.0) ** 2 + np.maximum(np.abs(ay) - hy, 0.0) ** 2,
            np.maximum(np.abs(bx) - hx, 0.0) ** 2 + np.maximum(np.abs(by) - hy, 0.0) ** 2,
        )
        # box corners against the segments; a corner under a segment means the two overlap
        ex, ey = bx - ax, by - ay
        ee = ex * ex + ey * ey
        # only the corners that are among the two lowest at either end of the sweep can reach the track
        low0 = sorted(range(4), key=lambda i: verts0[i][1])[:2]
        low1 = sorted(range(4), key=lambda i: verts1[i][1])[:2]
        for i in sorted(set(low0) | set(low1)):
            vx, vy = self._local_vertices[i]
            u = ((vx - ax) * ex + (vy - ay) * ey) / ee
            below = (u > 0.0) & (u < 1.0) & (ex * (vy - ay) - ey * (vx - ax) < 0.0)
            u = np.clip(u, 0.0, 1.0)
            d2 = np.minimum(d2, np.where(below, 0.0, (vx - ax - u * ex) ** 2 + (vy - ay - u * ey) ** 2))
        # the distance changes by at most the motion between samples, so on each interval it stays above
        # (d_a + d_b - motion / (samples - 1)) / 2
        dist = np.sqrt(d2)
        low = 0.5 * (dist[:-1] + dist[1:] - motion / (samples - 1)) - 1e-4
        flagged = close[(low < target + 0.25 * b2c.LINEAR_SLOP).any(axis=0)]
        return [int(k_lo + j) for j in flagged[::-1]]

    def _solve_toi(self, start: tuple, pose: list, vel: list) -> None:
        """Box2D's continuous-collision pass for the box against the static track (in place on pose and vel)."""
        alpha0 = 0.0
        c0 = list(start)
        sub_steps: dict[int, int] = {}
        disabled: set[int] = set()
        for _ in range(64):
            sweep = (c0[0], c0[1], c0[2], pose[0], pose[1], pose[2])
            min_alpha, min_k = 1.0, -1
            for k in self._toi_screen(sweep):
                if k in disabled or sub_steps.get(k, 0) > 8:
                    continue
                beta = self._time_of_impact(k, sweep)
                if beta is not None:
                    alpha = min(alpha0 + (1.0 - alpha0) * beta, 1.0)
                    if alpha < min_alpha:
                        min_alpha, min_k = alpha, k
            if min_k < 0 or min_alpha > 1.0 - 10.0 * 1.1920929e-07:
                return
            beta = (min_alpha - alpha0) / (1.0 - alpha0)
            toi_pose = [c0[i] + beta * (pose[i] - c0[i]) for i in range(3)]
            verts, norms = self._world_box(*toi_pose)
            sub_steps[min_k] = sub_steps.get(min_k, 0) + 1
            first = self._make_contact(min_k, *toi_pose, verts, norms)  # type: ignore[call-arg]
            if first is None:
                disabled.add(min_k)
                self._impulses.pop(min_k, None)
                continue
            contacts = [first]
            for k in self._edges_near(*toi_pose, 1.5 * self.radius):  # type: ignore[call-arg]
                if k != min_k:
                    contact = self._make_contact(k, *toi_pose, verts, norms)  # type: ignore[call-arg]
                    if contact is not None:
                        contacts.append(contact)
            # Box2D re-collides every pair of the box at the impact pose and keeps those manifolds (with the
            # impulses they matched) for the next step's warm start
            self._impulses = {contact[0]: [(p[1], p[2], p[3]) for p in contact[5]] for contact in contacts}
            self._solve_positions(contacts, toi_pose, b2c.TOI_BAUMGARTE, 20, -1.5 * b2c.LINEAR_SLOP)
            c0 = list(toi_pose)
            alpha0 = min_alpha
            constraints = self._velocity_constraints(contacts, *toi_pose, False, vel)  # type: ignore[call-arg]
            self._solve_velocities(constraints, vel)
            pose[0], pose[1], pose[2] = toi_pose
            self._integrate((1.0 - min_alpha) * self.dt, pose, vel)


class RllabMountainCarEnv(gym.Env):
    """
    rllab's Box2D mountain car (see the module docstring for the model and the differences from rllab).

    :param height_bonus: weight of the car's height in the reward (rllab: 1)
    :param goal_cart_pos: horizontal position that ends the episode successfully (rllab: 0.6)
    :param max_cart_pos: ``|x|`` at which the episode ends (rllab: 2, the hill tops)
    :param render_mode: only ``None`` is supported
    """

    metadata = {"render_modes": [], "render_fps": 20}

    def __init__(
        self,
        height_bonus: float = 1.0,
        goal_cart_pos: float = 0.6,
        max_cart_pos: float = 2.0,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None:
            raise ValueError("RllabMountainCarEnv does not render")
        self.render_mode = render_mode
        self.height_bonus = height_bonus
        self.goal_cart_pos = goal_cart_pos
        self.max_cart_pos = max_cart_pos
        self.physics = MountainCarPhysics()
        self.dt = self.physics.dt
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)
        big = np.float32(1e6)  # rllab's observation bound
        self.observation_space = spaces.Box(low=-big, high=big, shape=(2,), dtype=np.float32)

    def _observation(self) -> np.ndarray:
        state = self.physics.state
        obs = np.empty(2, dtype=np.float32)
        obs[0] = state[0]
        obs[1] = state[3]
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """
        Put the car back at the valley floor with a random horizontal speed in [-1, 1] m/s.

        :param seed: seed of the environment's random generator
        :param options: ``{"init_velocity": v}`` fixes the initial horizontal speed instead of sampling it
        :return: observation and an empty info dict
        """
        super().reset(seed=seed)
        if options is not None and "init_velocity" in options:
            xvel = float(options["init_velocity"])
        else:
            xvel = float(self.np_random.uniform(-1.0, 1.0))
        self.physics.reset_caches()
        self.physics.set_state(0.0, 0.05, 0.0, xvel, 0.0, 0.0)
        return self._observation(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """
        Push the car for one 0.05 s step.

        :param action: force (N), clipped to [-1, 1]
        :return: observation, reward ``-1 + height_bonus * y``, terminated, truncated (always False: the horizon
            is set by the TimeLimit wrapper), info with the car's height
        """
        force = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        self.physics.step(force)
        x, y = self.physics.state[0], self.physics.state[1]
        reward = -1.0 + self.height_bonus * y
        terminated = bool(x >= self.goal_cart_pos or abs(x) >= self.max_cart_pos)
        return self._observation(), float(reward), terminated, False, {"height": y}
