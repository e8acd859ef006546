"""The README's main job: one pick in the embedded stack writes its picture."""

from orchestrator.cli import main


def test_pick_writes_a_picture(tmp_path):
    rc = main(
        ["pick", "--seed", "7", "--layout", "B", "--clutter", "normal", "--out", str(tmp_path)]
    )
    assert (tmp_path / "pick.png").stat().st_size > 50_000
    assert rc == 0
