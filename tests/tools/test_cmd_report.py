from tools.cli import main


def test_report_reproduces_the_fixed_gain_failure(tmp_path):
    out = tmp_path / "results"
    assert main(["report", "--out", str(out), "--only", "fixed-circle", "--only", "fixed-tangent"]) == 0
    page = (out / "README.md").read_text()
    assert "| fixed-circle | circle | fixed |" in page
    row = next(line for line in page.splitlines() if line.startswith("| fixed-tangent |"))
    assert "| yes, t = " in row  # the thesis' failure on the tangent-yaw circle
    assert "% of the lap" in page and (out / "fixed-tangent.png").stat().st_size > 10_000


def test_report_unknown_case_is_a_user_error(tmp_path, capsys):
    assert main(["report", "--out", str(tmp_path), "--only", "nope"]) == 2
    assert "no case" in capsys.readouterr().err
