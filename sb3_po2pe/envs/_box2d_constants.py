"""
Numerical constants of the Box2D 2.3 solver that rllab's Box2D tasks ran on.

They are not tunables of ours: they fix how Box2D moved rllab's bodies (and so how the thesis's cart-pole
behaved), and the package's re-implementation of the cart-pole uses them to reproduce that behaviour. (The
mountain car runs on Box2D itself.)
"""

import math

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
