"""bench.py: the env's throughput and the split of a training iteration, on a few robots."""
import pytest

import bench


@pytest.mark.slow
def test_train_split_times_every_part_of_early_and_late_iterations(capsys):
    rows = bench.train_split(iterations=1, late=5, preset="smoke")       # 8 robots, 1 worker
    assert [r["iteration"] for r in rows] == [1, 6]                       # from 0, and from 5
    for r in rows:
        assert set(r) == {"iteration", "wall", "w0_bullet", "w0_python", *bench.MAIN_PARTS,
                          "updates_share", "wall_per_bullet"}
        assert all(r[k] > 0 for k in r if k != "iteration"), r
        # the main process's parts happen one after another inside the iteration's wall time
        assert sum(r[part] for part in bench.MAIN_PARTS) <= r["wall"] * 1.001, r
        # the worker's CPU time in Bullet is spent while the main process waits in env.step
        assert r["w0_bullet"] + r["w0_python"] <= r["env_step"] * 1.05 + 0.01, r
        assert r["updates_share"] == pytest.approx((r["disc_update"] + r["ppo_update"]) / r["wall"])
        assert r["wall_per_bullet"] == pytest.approx(r["wall"] / r["w0_bullet"])
    text = bench.format_split(rows)
    assert text.splitlines()[0].split() == list(rows[0]) and len(text.splitlines()) == 3


@pytest.mark.slow
def test_env_bench_prints_its_rate(capsys):
    bench.env_bench(sizes=(4,), steps=5, num_workers=1)
    out = capsys.readouterr().out
    assert "robots=4 workers=1" in out and out.strip().splitlines()[-1].startswith("bench: policy_steps_per_s=")
    assert bench.main(["--nonsense"]) == 2
