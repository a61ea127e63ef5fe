"""
rllab's Box2D cart-pole (``rllab/envs/box2d/cartpole_env.py``) as a Gymnasium environment.

The world of rllab's ``cartpole.xml.mako``: a cart (box 4/sqrt(12) m x 3/sqrt(12) m, density 1, so 1 kg) on a
prismatic joint along a static horizontal track, and a pole (0.1 m x 1 m rectangle, density 1, so 0.1 kg, its
centre of mass 0.5 m above the pivot) hinged on top of the cart by a revolute joint. Gravity is pybox2d's default
10 m/s^2 (the XML sets none). No contact ever acts (the joints disable collisions between the bodies they connect,
and the pole and the track share a negative collision group), so friction plays no role, and Box2D applies no
damping. The action is a horizontal force in newtons on the cart's centre, clipped to [-10, 10]: rllab's
action space is ``Box(-10, 10)`` and the force is the action itself, without rescaling.

We integrate the two-degree-of-freedom Lagrangian equations of this mechanism with semi-implicit Euler at rllab's
0.05 s step (Box2D integrates each body's velocity, resolves the joint constraints, then moves the bodies with
the new velocities; on this mechanism the two agree to about 1e-3 over many steps). Box2D's velocity clamps and
its sleeping rule (bodies slower than 1 cm/s and 2 deg/s for 0.5 s have their velocities zeroed) are reproduced
too.

Observation (float32): cart position and velocity, pole angle (counter-clockwise, 0 upright) and angular velocity,
as in rllab. Reward: ``10 - (1 - cos(angle)) - 1e-5 * action^2`` on steps that end alive and 0 on the failing step
(rllab computes it after the step, with the unclipped action). Termination: ``|x| > 2.4`` or ``|angle| > 0.2``.
The registered id ``RllabCartPole-v0`` limits episodes to 500 steps, so the best return is just below 5000.

Reset: rllab draws ``(x, x_dot, angle, angle_dot)`` uniformly within 5 % of ``(2.4, 4, 0.2, 4)`` and writes them
into the Box2D bodies: the cart's position and velocity, and the pole's angle and angular velocity, but it leaves
the pole's hinge at x = 0 and its centre of mass at rest. Box2D's joint solver then snaps the pole back onto the
cart during the first step, which kicks the pole by about ``1.46 * x`` rad (up to 0.175 rad, close to the 0.2
rad failure angle) and mixes the velocities. With ``reset_artifact=True`` (the default) we reproduce that first
step (the velocities are projected onto the joint constraint like Box2D's impulse solver does, the positions are
projected after the first drift like its position solver does; this matches Box2D to about 1e-3 rad), so the
task is as hard as the one the thesis solved. ``reset_artifact=False`` starts from the drawn state itself, as
rllab's code evidently intended. Either way ``reset`` returns the drawn state, as rllab did.

Deliberate differences from rllab (see also ``docs/tasks.md``):

* no Box2D (reduced-coordinate equations, double precision; trajectories agree to ~1e-3 over tens of steps);
* the sleep timer is cleared on ``reset`` (Box2D kept it across rllab's resets);
* no observation/action noise and no ``position_only`` option (rllab's defaults were off).
"""

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_po2pe.envs import _box2d_constants as b2c

CART_WIDTH = 4.0 / math.sqrt(12.0)
CART_HEIGHT = 3.0 / math.sqrt(12.0)
POLE_WIDTH = 0.1
POLE_LENGTH = 1.0


class RllabCartPoleEnv(gym.Env):
    """
    rllab's Box2D cart-pole (see the module docstring for the model and the differences from rllab).

    :param reset_artifact: reproduce how rllab's reset left the pole off its hinge (see the module docstring)
    :param normalized_actions: act in [-1, 1] (force = 10 * action), like rllab's ``normalize`` wrapper that its
        experiments usually applied; by default the action is the force in N, as in rllab's raw environment
    :param render_mode: only ``None`` is supported
    """

    metadata = {"render_modes": [], "render_fps": 20}

    # task parameters (rllab's CartpoleEnv)
    max_pole_angle = 0.2
    max_cart_pos = 2.4
    max_cart_speed = 4.0
    max_pole_speed = 4.0
    reset_range = 0.05
    # physics (rllab's cartpole.xml.mako and Box2D's defaults)
    dt = 0.05
    gravity = b2c.GRAVITY
    cart_mass = 1.0 * CART_WIDTH * CART_HEIGHT  # density 1
    pole_mass = 1.0 * POLE_WIDTH * POLE_LENGTH
    pole_com = 0.5 * POLE_LENGTH  # distance from the hinge to the pole's centre of mass
    pole_inertia = pole_mass * (POLE_WIDTH**2 + POLE_LENGTH**2) / 12.0  # about its centre of mass
    force_limit = 10.0

    def __init__(self, reset_artifact: bool = True, normalized_actions: bool = False, render_mode: str | None = None) -> None:
        super().__init__()
        if render_mode is not None:
            raise ValueError("RllabCartPoleEnv does not render")
        self.render_mode = render_mode
        self.reset_artifact = reset_artifact
        self.normalized_actions = normalized_actions
        self._action_scale = self.force_limit if normalized_actions else 1.0
        bound = 1.0 if normalized_actions else self.force_limit
        self.action_space = spaces.Box(low=-bound, high=bound, shape=(1,), dtype=np.float32)
        big = np.float32(1e6)  # rllab's observation bound
        self.observation_space = spaces.Box(low=-big, high=big, shape=(4,), dtype=np.float32)
        self._total_mass = self.cart_mass + self.pole_mass
        self._ml = self.pole_mass * self.pole_com
        self._hinge_inertia = self.pole_inertia + self.pole_mass * self.pole_com**2
        self._sleep_steps = b2c.steps_to_sleep(self.dt)
        self._state = [0.0, 0.0, 0.0, 0.0]
        self._hinge_gap = 0.0
        self._rest_steps = 0

    # ------------------------------------------------------------------ physics
    def _accelerations(self, theta: float, theta_dot: float, force: float) -> tuple[float, float]:
        """Cart and pole accelerations of the mechanism (Lagrange's equations in x and the pole angle)."""
        ml = self._ml
        c, s = math.cos(theta), math.sin(theta)
        det = self._total_mass * self._hinge_inertia - (ml * c) ** 2
        rhs_x = force - ml * s * theta_dot * theta_dot
        rhs_t = ml * self.gravity * s
        x_acc = (self._hinge_inertia * rhs_x + ml * c * rhs_t) / det
        t_acc = (ml * c * rhs_x + self._total_mass * rhs_t) / det
        return x_acc, t_acc

    def _project_velocities(self, x_dot: float, theta: float, theta_dot: float) -> tuple[float, float]:
        """
        Velocities after Box2D's impulse solver joins a cart moving at ``x_dot`` to a pole spinning at ``theta_dot``
        about a resting centre of mass (momentum-consistent projection onto the hinge constraint).
        """
        ml = self._ml
        c = math.cos(theta)
        det = self._total_mass * self._hinge_inertia - (ml * c) ** 2
        p_x = self.cart_mass * x_dot
        p_t = self.pole_inertia * theta_dot
        return (self._hinge_inertia * p_x + ml * c * p_t) / det, (ml * c * p_x + self._total_mass * p_t) / det

    def _close_hinge(self, x: float, theta: float, gap: float) -> tuple[float, float]:
        """
        Positions after Box2D's position solver closes a hinge gap (cart at ``x``, pole hinged at ``x - gap``):
        the mass-weighted closest configuration in which the pole sits on the cart (Gauss-Newton).
        """
        m_c, m_p, i_p, arm = self.cart_mass, self.pole_mass, self.pole_inertia, self.pole_com
        com_x0 = x - gap - arm * math.sin(theta)
        com_y0 = arm * math.cos(theta)
        xn, tn = x, theta
        for _ in range(4):
            c, s = math.cos(tn), math.sin(tn)
            rx, ry = xn - arm * s - com_x0, arm * c - com_y0
            # gradient and Gauss-Newton matrix of m_c dx^2 + m_p |com - com0|^2 + i_p dtheta^2
            g0 = m_c * (xn - x) + m_p * rx
            g1 = i_p * (tn - theta) + m_p * (-arm * c * rx - arm * s * ry)
            h00 = m_c + m_p
            h01 = -m_p * arm * c
            h11 = i_p + m_p * arm * arm
            det = h00 * h11 - h01 * h01
            xn -= (h11 * g0 - h01 * g1) / det
            tn -= (h00 * g1 - h01 * g0) / det
        return xn, tn

    def _sleep_check(self) -> None:
        """Box2D's sleeping rule: after 0.5 s with both bodies (nearly) still, their velocities are zeroed."""
        _, x_dot, theta, theta_dot = self._state
        lin2 = b2c.LINEAR_SLEEP_TOLERANCE**2
        com_vx = x_dot - self.pole_com * math.cos(theta) * theta_dot
        com_vy = -self.pole_com * math.sin(theta) * theta_dot
        resting = (
            x_dot * x_dot <= lin2
            and com_vx * com_vx + com_vy * com_vy <= lin2
            and theta_dot * theta_dot <= b2c.ANGULAR_SLEEP_TOLERANCE**2
        )
        if not resting:
            self._rest_steps = 0
            return
        self._rest_steps += 1
        if self._rest_steps >= self._sleep_steps:
            self._state[1] = self._state[3] = 0.0
            self._rest_steps = 0

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """
        Draw a start state uniformly within 5 % of the bounds (or take ``options["init_state"]``).

        :param seed: seed of the environment's random generator
        :param options: ``{"init_state": (x, x_dot, angle, angle_dot)}`` fixes the drawn state
        :return: the drawn state (float32) and an empty info dict
        """
        super().reset(seed=seed)
        if options is not None and "init_state" in options:
            drawn = [float(v) for v in np.asarray(options["init_state"], dtype=np.float64).reshape(4)]
        else:
            bounds = np.array([self.max_cart_pos, self.max_cart_speed, self.max_pole_angle, self.max_pole_speed])
            drawn = [float(v) for v in self.np_random.uniform(-self.reset_range * bounds, self.reset_range * bounds)]
        x, x_dot, theta, theta_dot = drawn
        self._rest_steps = 0
        if self.reset_artifact:
            x_dot, theta_dot = self._project_velocities(x_dot, theta, theta_dot)
            self._hinge_gap = x  # rllab left the hinge at x = 0
        else:
            self._hinge_gap = 0.0
        self._state = [x, x_dot, theta, theta_dot]
        return np.array(drawn, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """
        Push the cart for one 0.05 s step.

        :param action: force on the cart in N (clipped to [-10, 10] for the dynamics; the control cost uses it as
            given, like rllab), or a tenth of it with ``normalized_actions`` (then clipped first, like rllab's
            ``normalize``)
        :return: observation, reward, terminated, truncated (always False: the horizon is set by the TimeLimit
            wrapper), empty info
        """
        u = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if self.normalized_actions:
            u = min(max(self._action_scale * u, -self.force_limit), self.force_limit)
        force = min(max(u, -self.force_limit), self.force_limit)
        x, x_dot, theta, theta_dot = self._state
        dt = self.dt
        x_acc, t_acc = self._accelerations(theta, theta_dot, force)
        x_dot += dt * x_acc
        theta_dot += dt * t_acc
        # Box2D's per-step motion limits (never reached before the pole falls)
        if abs(dt * x_dot) > b2c.MAX_TRANSLATION:
            x_dot = math.copysign(b2c.MAX_TRANSLATION / dt, x_dot)
        if abs(dt * theta_dot) > b2c.MAX_ROTATION:
            theta_dot = math.copysign(b2c.MAX_ROTATION / dt, theta_dot)
        x += dt * x_dot
        theta += dt * theta_dot
        if self._hinge_gap != 0.0:
            x, theta = self._close_hinge(x, theta, self._hinge_gap)
            self._hinge_gap = 0.0
        state = self._state
        state[0], state[1], state[2], state[3] = x, x_dot, theta, theta_dot
        self._sleep_check()
        terminated = abs(x) > self.max_cart_pos or abs(theta) > self.max_pole_angle
        if terminated:
            reward = 0.0
        else:
            reward = 10.0 - (1.0 - math.cos(theta)) - 1e-5 * u * u
        return np.array(state, dtype=np.float32), reward, terminated, False, {}
