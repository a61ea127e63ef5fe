"""Callbacks used by the package's zoo hyper-parameter files."""

from stable_baselines3.common.callbacks import BaseCallback


class StopTrainingOnMaxIterations(BaseCallback):
    """
    Stop training after a number of iterations (collections of a batch followed by an update): the
    thesis's "max iterations" of Appendix B, for PO²PE (one batch of n episodes per iteration) and for
    on-policy algorithms such as TRPO (one batch of ``n_steps`` per iteration).

    The zoo stops a run on ``n_timesteps``; the hyper-parameter files set ``n_timesteps`` to the
    largest budget the thesis's iterations can use (iterations × episodes × horizon) and let this
    callback stop the run at the thesis's iteration count. Training stops at the first step of the
    iteration after the last one (that single step is counted in ``num_timesteps``; its partial batch
    is dropped and the model is saved as it was after the last update).

    Use it in a zoo yml file::

        callback:
          - sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations:
              max_iterations: 500

    :param max_iterations: number of iterations after which training stops
    :param verbose: 1 prints a message when training is stopped
    """

    def __init__(self, max_iterations: int, verbose: int = 0):
        super().__init__(verbose=verbose)
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
            raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
        self.max_iterations = max_iterations
        self.n_iterations = 0

    def _on_rollout_end(self) -> None:
        self.n_iterations += 1

    def _on_step(self) -> bool:
        continue_training = self.n_iterations < self.max_iterations
        if not continue_training and self.verbose >= 1:
            print(f"Stopping training: {self.n_iterations} iterations reached (max_iterations={self.max_iterations})")
        return continue_training
