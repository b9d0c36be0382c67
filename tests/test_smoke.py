from stewart_model.cli import main


def test_geometry_command_runs(capsys):
    assert main(["geometry", "--json"]) == 0
    assert '"home_pose"' in capsys.readouterr().out
