"""``scripts/bringup --help`` says where the node logs and a relative --record go."""

import pytest

from targeting_bringup import graph


def test_help_says_runs_go_under_the_current_directory(capsys):
    with pytest.raises(SystemExit) as done:
        graph.main(["--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "runs/TIMESTAMP under the current directory" in text
    assert "DIR (relative: to the current directory)" in text
