"""The command line and the reproduce job."""

import json

import matplotlib.pyplot as plt
import pytest

from polyctl.cli import main


def test_reproduce_writes_every_artifact(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--t-end", "16"]) == 0
    for name in ("fig5.png", "fig6.png", "bode_full_vs_reduced.png", "step_full_vs_reduced.png",
                 "metrics.json"):
        assert (out / name).stat().st_size > 1000, name
    data = json.loads((out / "metrics.json").read_text())
    assert set(data["closed_loop"]) == {f"{c}/{k}" for c in ("nominal", "changed")
                                        for k in ("str", "fixed", "oracle")}
    assert data["comparison"]["estimates_within_bounds"] is True
    printed = capsys.readouterr().out
    assert "RMS t>=15s" in printed and "reduced paper" in printed
    # the table's note names the cases by their scenarios
    assert "'nominal': nominal plant; 'changed': paper: D x 0.8 from t = 10 s" in printed
    assert plt.get_fignums() == []  # every figure written is closed


def test_params_command(capsys):
    assert main(["params"]) == 0
    text = capsys.readouterr().out
    assert "5.33e-05" in text and "m^2/s" in text


@pytest.mark.parametrize("bad", ["0", "-3", "nan", "abc", "inf", "5", "15"])
def test_bad_horizon_is_refused(bad, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--t-end", bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--t-end" in err and bad in err


def test_reproduce_refuses_a_horizon_without_an_after_window(tmp_path):
    from polyctl.paper.figures import reproduce

    with pytest.raises(ValueError, match="must exceed 15"):
        reproduce(str(tmp_path), t_end=12.0, verbose=False)
    assert not any(tmp_path.iterdir())  # refused before any work
