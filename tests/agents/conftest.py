import pytest
import torch


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Tiny networks on shared CPU cores: one thread is much faster than contended threads."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def killed_local_grid(tmp_path_factory):
    """The tiny grid on the local backend, killed once a run is done and rerun to the end:
    shared by the experiment tests and the Ray tests (which compare their files with it)."""
    from tests.agents.grid_helpers import kill_then_rerun

    return kill_then_rerun(tmp_path_factory.mktemp("experiment"))
