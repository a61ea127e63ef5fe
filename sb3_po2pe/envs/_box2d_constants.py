"""
Numerical constants of the Box2D 2.3 solver that rllab's Box2D tasks ran on.

They are not tunables of ours: they fix how Box2D resolved joints and contacts (and so how the thesis's
cart-pole and mountain car behaved), and the numpy re-implementations in this package use them so as to
reproduce that behaviour.
"""

import math

#: Allowed penetration / joint error before the position solver reacts (m).
LINEAR_SLOP = 0.005
#: Angular tolerance used by the collision code (rad).
ANGULAR_SLOP = 2.0 / 180.0 * math.pi
#: "Skin" radius that Box2D gives every polygon and edge shape (m).
POLYGON_RADIUS = 2.0 * LINEAR_SLOP
#: Fraction of the contact penetration removed per position iteration.
BAUMGARTE = 0.2
#: Fraction of the penetration removed per position iteration in a continuous-collision sub-step.
TOI_BAUMGARTE = 0.75
#: Largest positional correction of one contact point per position iteration (m).
MAX_LINEAR_CORRECTION = 0.2
#: Largest distance a body may travel in one world step (m); faster bodies have their velocity scaled down.
MAX_TRANSLATION = 2.0
#: Largest rotation of a body in one world step (rad).
MAX_ROTATION = 0.5 * math.pi
#: A body whose speeds stay below the tolerances for this long (s) is put to sleep: its velocities are zeroed.
TIME_TO_SLEEP = 0.5
#: Linear speed below which a body counts as resting (m/s).
LINEAR_SLEEP_TOLERANCE = 0.01
#: Angular speed below which a body counts as resting (rad/s).
ANGULAR_SLEEP_TOLERANCE = 2.0 / 180.0 * math.pi
#: Default gravity of pybox2d's ``b2World`` (rllab's XML files do not override it) (m/s^2).
GRAVITY = 10.0


def steps_to_sleep(dt: float) -> int:
    """
    Number of consecutive "resting" world steps after which Box2D puts an island to sleep.

    Box2D accumulates the step length in single precision and compares the sum with :data:`TIME_TO_SLEEP`.

    :param dt: world time step (s)
    :return: number of steps
    """
    import numpy as np

    total = np.float32(0.0)
    steps = 0
    while total < np.float32(TIME_TO_SLEEP):
        total = np.float32(total + np.float32(dt))
        steps += 1
    return steps
