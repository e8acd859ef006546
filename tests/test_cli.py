"""The README's main job: one pick through the embedded stack writes its picture."""

from orchestrator.cli import main


def test_pick_through_the_embedded_stack_writes_a_picture(tmp_path):
    rc = main(
        [
            "pick",
            "--prompt",
            "green apple",
            "--seed",
            "5",
            "--layout",
            "B",
            "--clutter",
            "normal",
            "--out",
            str(tmp_path),
        ]
    )
    assert (tmp_path / "pick.png").stat().st_size > 50_000
    assert rc == 0


def test_plan_through_the_embedded_stack_prints_ranked_grasps(tmp_path, capsys):
    rc = main(["plan", "--prompt", "green apple", "--seed", "5", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "category apple" in out and "grasp 1: score" in out
    assert (tmp_path / "plan.png").stat().st_size > 50_000
