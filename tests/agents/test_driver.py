"""The local driver's share of cores: a grid's tail gets the idle workers' threads."""

import torch

from lamp_agents.experiment.driver import THREADS_FILE, StepFile, _Reporter, share_threads


def test_busy_workers_share_the_cores_of_the_pool(tmp_path):
    assert share_threads(tmp_path, workers=4, busy=4) == 1
    assert share_threads(tmp_path, workers=4, busy=3) == 1
    assert share_threads(tmp_path, workers=4, busy=2) == 2
    assert share_threads(tmp_path, workers=4, busy=1) == 4
    assert StepFile.read(tmp_path / THREADS_FILE) == 4


def test_a_job_takes_the_threads_its_driver_grants_when_it_reports(tmp_path):
    threads, seen = torch.get_num_threads(), []
    try:
        torch.set_num_threads(1)
        report = _Reporter(seen.append, tmp_path / THREADS_FILE)
        report(10)  # under a report's batch: nothing sent, nothing read
        assert seen == [] and torch.get_num_threads() == 1
        share_threads(tmp_path, workers=2, busy=1)
        report.flush()
        assert seen == [10] and torch.get_num_threads() == 2
        share_threads(tmp_path, workers=2, busy=2)
        report(64)
        assert seen == [10, 64] and torch.get_num_threads() == 1
        (tmp_path / THREADS_FILE).unlink()  # no driver's grant (Ray): the threads stay
        torch.set_num_threads(3)
        report.flush()
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(threads)
