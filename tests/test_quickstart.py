"""The README's training command, shortened: it prints the curve, saves the model, the csv and the plot."""

import os

import pandas as pd

from sb3_po2pe import PO2PE
from sb3_po2pe.quickstart import main


def test_quickstart_writes_model_curve_and_plot(tmp_path, capsys):
    main(["--iterations", "3", "--seed", "1", "--output", str(tmp_path)])
    out = capsys.readouterr().out
    assert "mean return" in out and out.count("\n") >= 4
    log = pd.read_csv(tmp_path / "progress.csv")
    assert len(log) == 3 and (log["time/episodes"] == [100, 200, 300]).all()
    assert log["rollout/batch_return_mean"].between(0, 5000).all()
    with open(tmp_path / "learning_curve.png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    model = PO2PE.load(os.path.join(tmp_path, "po2pe_rllab_cartpole.zip"))
    assert model.n_episodes == 100 and model.delta == 0.75
