"""``lamp experiment --backend ray``: the tiny grid lands as with the local backend, a lost node's
unit is retried, a killed driver resumes."""

import json
import threading
import time

import pytest

from lamp_agents.cli import main
from lamp_agents.experiment.ray_backend import unit_resources
from tests.agents.grid_helpers import (
    ARGS,
    RUNS,
    TASK,
    assert_one_curve_per_run,
    kill_then_rerun,
    rows,
)
from tests.deadlines import deadline, seconds

pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray_grid")  # one worker builds the module's grid
# A local Ray instance or cluster per test, 1-1.5 min each on 2 cores: with -m slow.
on_a_ray_instance = pytest.mark.slow


@pytest.fixture(scope="module")
def killed_ray_grid(tmp_path_factory):
    """The tiny grid on a local Ray instance, its driver SIGKILLed once a run is done, rerun."""
    return kill_then_rerun(tmp_path_factory.mktemp("ray"), "--backend", "ray", first_run_within=300)


def summary_shape(logdir):
    summary = json.loads((logdir / "summary.json").read_text())
    runs = {(r["arm"], r["task"], str(r["seed"])) for r in summary["runs"]}
    return runs, set(summary), {arm: set(v) for arm, v in summary["arms"].items()}


@on_a_ray_instance
def test_a_killed_ray_driver_resumes_with_every_run_once(killed_ray_grid):
    assert 1 <= len(killed_ray_grid.done) < len(RUNS), "killed mid-experiment"
    finished = len(RUNS) - len(killed_ray_grid.done)
    assert f"{finished} run(s) finished in this call" in killed_ray_grid.rerun_stdout
    assert_one_curve_per_run(killed_ray_grid.logdir)


@on_a_ray_instance
def test_the_tiny_grid_on_ray_gives_the_local_backends_files(killed_ray_grid, capsys):
    ray_dir = killed_ray_grid.logdir
    runs, keys, arms = summary_shape(ray_dir)
    assert runs == RUNS
    assert keys == {"score", "tasks", "runs", "arms", "probability_of_improvement",
                    "bootstrap_reps"}  # fmt: skip
    assert arms == {arm: {"iqm_success_auc", "ci95", "final_success_mean", "runs"}
                    for arm in ("scratch", "lamp")}  # fmt: skip
    for name in ("finetune_curves.png", "sample_efficiency.png", "pretrain_curves.png"):
        assert (ray_dir / name).stat().st_size > 10_000
    done = rows(ray_dir / "runs_done.csv")
    assert main([*ARGS, "--backend", "ray", "--logdir", str(ray_dir)]) == 0  # all done: skipped
    assert rows(ray_dir / "runs_done.csv") == done
    assert "0 run(s) finished in this call" in capsys.readouterr().out


def test_a_cuda_experiment_asks_ray_for_one_gpu_per_unit_and_refuses_a_cluster_without(
    tmp_path, capsys
):
    assert unit_resources("cpu", {"CPU": 2.0}) == {"num_cpus": 1}
    assert unit_resources("cuda", {"CPU": 8.0, "GPU": 2.0}) == {"num_cpus": 1, "num_gpus": 1}
    with pytest.raises(ValueError, match="the Ray cluster has no GPU"):
        unit_resources("cuda", {"CPU": 8.0})
    with pytest.raises(SystemExit):  # Ray assigns the GPU: a fixed index would be wrong there
        main([*ARGS, "--backend", "ray", "--device", "cuda:1", "--logdir", str(tmp_path)])
    assert "give --device cuda (Ray picks the GPU)" in capsys.readouterr().err


@on_a_ray_instance
def test_a_lost_node_s_run_is_retried_and_every_run_recorded_once(tmp_path):
    import ray
    from ray.cluster_utils import Cluster

    from lamp_agents.experiment import get_preset, run_experiment
    from lamp_agents.experiment.units import STEPS_FILE

    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "_system_config": {"worker_niceness": 0}},
    )
    doomed = cluster.add_node(num_cpus=1)
    cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address)
    logdir, errors = tmp_path / "grid", []
    # units long enough (tens of seconds) to be caught running
    longer = get_preset("tiny", pretrain_steps=400, finetune_steps=400, eval_every=200)

    def drive():
        try:
            run_experiment(longer, arms=["scratch", "lamp"], tasks=[TASK], seeds=[0],
                           logdir=logdir, backend="ray", progress=False)  # fmt: skip
        except Exception as error:  # noqa: BLE001  (reported by the assertion below)
            errors.append(error)

    driver = threading.Thread(target=drive)
    driver.start()
    try:
        # Both nodes busy (the scratch run and the lamp pretraining have begun, neither has
        # ended): removing one kills a unit, which Ray must run again on the other.
        limit = deadline(300)

        def started() -> list:
            return [p for p in logdir.glob("*/*/" + STEPS_FILE) if p.read_text() not in ("", "0")]

        while len(started()) < 2 and driver.is_alive():
            assert time.monotonic() < limit, "the units never started"
            time.sleep(0.2)
        assert not (logdir / "runs_done.csv").exists() and not list(logdir.glob("pretrain/*/DONE"))
        cluster.remove_node(doomed)  # it held one of the two running units (1 CPU each)
        driver.join(timeout=seconds(600))
        assert not driver.is_alive() and not errors, errors
        assert_one_curve_per_run(logdir)
    finally:
        ray.shutdown()
        cluster.shutdown()
