"""Device names are checked where a user gives them, with a message saying why one is refused."""

import pytest
import torch

from lamp_agents.common.devices import check_device


def test_devices_lamp_runs_on() -> None:
    assert check_device("cpu") == "cpu"
    assert check_device("cuda:3", on_this_machine=False) == "cuda:3"  # a Ray cluster's GPU


@pytest.mark.parametrize("name", ["xpu", "meta", "hpu", "xla"])
def test_device_kinds_torch_knows_but_lamp_does_not_run_on(name: str) -> None:
    # each used to pass, then fail inside a run (xpu: an AssertionError, meta: .item())
    for here in (True, False):
        with pytest.raises(ValueError, match=f"^{name}: lamp runs on cpu, cuda, mps devices only$"):
            check_device(name, on_this_machine=here)


@pytest.mark.skipif(torch.backends.mps.is_available(), reason="this machine has an MPS device")
def test_mps_where_the_build_or_the_machine_lacks_it() -> None:
    # used to pass, then fail in the run: "PyTorch is not linked with support for mps devices"
    lacks = "this machine has no MPS device" if torch.backends.mps.is_built() else "MPS support"
    with pytest.raises(ValueError, match=f"^mps: .*{lacks}"):
        check_device("mps")
