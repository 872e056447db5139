import pytest

from model_export.__main__ import main


@pytest.mark.parametrize("command", ["params", "train", "evaluate", "export"])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    assert "usage: python -m model_export " + command in capsys.readouterr().out


def test_train_requires_data_mode_and_out(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--mode", "rgbd"])
    assert "--data" in capsys.readouterr().err


def test_evaluate_takes_a_checkpoint_or_an_onnx_file_not_both(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--checkpoint", "a.pt", "--onnx", "a.onnx", "--data", "d"])
    assert "not allowed with" in capsys.readouterr().err
