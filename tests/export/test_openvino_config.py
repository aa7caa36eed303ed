"""OpenVINO's compile properties: CPU pinning off for jobs that take part of the machine."""

import numpy as np
import pytest
import torch

from bdtrack.export import openvino as ov_export


@pytest.mark.parametrize(
    ("cores", "threads", "pinning"),
    [(2, 1, False), (16, 4, False), (2, 2, None), (4, None, None), (1, 1, None)],
)
def test_pinning_is_off_below_the_core_count(monkeypatch, cores, threads, pinning):
    monkeypatch.setattr(ov_export.os, "cpu_count", lambda: cores)
    conf = ov_export.compile_config("fp32", threads)
    assert conf.get("ENABLE_CPU_PINNING") is pinning
    assert conf.get("INFERENCE_NUM_THREADS") == threads
    assert conf["NUM_STREAMS"] == 1 and conf["PERFORMANCE_HINT"] == "LATENCY"


def test_the_properties_compile_and_run(monkeypatch):
    ov = pytest.importorskip("openvino")
    monkeypatch.setattr(ov_export.os, "cpu_count", lambda: 8)
    conf = ov_export.compile_config("fp32", 1)
    assert conf["ENABLE_CPU_PINNING"] is False
    net = torch.nn.Linear(8, 3)
    compiled = ov.Core().compile_model(ov.convert_model(net, example_input=torch.zeros(1, 8)), "CPU", conf)
    assert compiled.get_property("ENABLE_CPU_PINNING") is False
    x = np.arange(8, dtype=np.float32)[None]
    np.testing.assert_allclose(
        compiled.create_infer_request().infer({0: x})[0], net(torch.from_numpy(x)).detach(), rtol=1e-5, atol=1e-6
    )
