"""The ``policy`` controller's checks: every bad policy file exits 2 at validation, naming
the field and the cause; a model that answers NaN at run time costs commands, as any
controller's NaN does; ONNX policies run in a run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from onnx import TensorProto, helper, numpy_helper

import tether.envs as te
from learnkit import ACT, OBS, policy_document, random_mlp, rollout, short, write_json
from runkit import tether
from tether_agent.registry import choices
from tether_core.errors import InputError
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario


def with_policy(params: dict[str, Any]) -> dict[str, Any]:
    doc = short("unicycle_rendezvous", 1.0)
    doc["task"]["controller"] = {"use": "policy", "params": params}
    return doc


def validate(doc: dict[str, Any], tmp_path: Path) -> tuple[int, str]:
    out = tether("validate", str(write_json(doc, tmp_path / "s.json")))
    return out.returncode, out.stdout + out.stderr


def test_a_good_policy_validates(tmp_path: Path) -> None:
    path = te.save_mlp(tmp_path / "p.npz", random_mlp(OBS.size).layers, observation=OBS)
    code, text = validate(with_policy({"path": str(path)}), tmp_path)
    assert code == 0, text


def nan_onnx(path: Path, inputs: int, outputs: int, input_dims: list[Any] | None = None) -> Path:
    """An ONNX model whose answer is 0/0 (NaN) for any observation."""
    x = helper.make_tensor_value_info("obs", TensorProto.DOUBLE, input_dims or ["n", inputs])
    y = helper.make_tensor_value_info("act", TensorProto.DOUBLE, ["n", outputs])
    w = numpy_helper.from_array(np.zeros((inputs, outputs)), "W")
    nodes = [helper.make_node("MatMul", ["obs", "W"], ["z"]),
             helper.make_node("Div", ["z", "z"], ["act"])]
    model = helper.make_model(helper.make_graph(nodes, "nan", [x], [y], initializer=[w]),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path.write_bytes(model.SerializeToString())
    return path


@pytest.mark.parametrize("case", ["missing", "inputs", "outputs", "trained_otherwise",
                                  "suffix", "onnx_outputs", "onnx_inputs", "not_onnx"])
def test_a_bad_policy_exits_2_at_validation(tmp_path: Path, case: str) -> None:
    params: dict[str, Any]
    if case == "missing":
        params, want = {"path": str(tmp_path / "none.npz")}, "does not exist"
    elif case == "inputs":
        path = te.save_mlp(tmp_path / "p.npz", random_mlp(10).layers)
        params, want = {"path": str(path)}, "takes 10 inputs, and the observation"
    elif case == "outputs":
        path = te.save_mlp(tmp_path / "p.npz", random_mlp(OBS.size, out=3).layers,
                           observation=OBS)
        params, want = {"path": str(path)}, "gives 3 outputs, and the action"
    elif case == "trained_otherwise":
        path = te.save_mlp(tmp_path / "p.npz", random_mlp(OBS.size).layers, observation=OBS)
        params = {"path": str(path), "observation": {"neighbors": 3, "obstacles": 2}}
        want = "was trained with the observation"
    elif case == "suffix":
        (tmp_path / "p.pt").write_bytes(b"x")
        params, want = {"path": str(tmp_path / "p.pt")}, "is a .npz"
    elif case == "onnx_outputs":
        path = te.save_onnx(tmp_path / "p.onnx", random_mlp(OBS.size, out=3).layers)
        params, want = {"path": str(path), "observation": OBS.model_dump()}, "gives 3 outputs"
    elif case == "onnx_inputs":  # its input's width is left open: found out by running it
        path = nan_onnx(tmp_path / "p.onnx", 10, 2, input_dims=["n", "width"])
        params = {"path": str(path), "observation": OBS.model_dump()}
        want = f"does not take an observation of {OBS.size} numbers"
    else:
        (tmp_path / "p.onnx").write_bytes(b"not a model")
        params, want = {"path": str(tmp_path / "p.onnx")}, "cannot be loaded by onnxruntime"
    # what `tether validate` and `tether run` check: an InputError (exit 2) naming it
    with pytest.raises(InputError) as caught:
        choices(parse_scenario(with_policy(params)))
    text = str(caught.value)
    assert "task.controller.params" in text and want in text, text


def test_the_command_line_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    path = te.save_mlp(tmp_path / "p.npz", random_mlp(10).layers)
    code, text = validate(with_policy({"path": str(path)}), tmp_path)
    assert code == 2 and "takes 10 inputs" in text, text
    run = tether("run", str(tmp_path / "s.json"), "--out", str(tmp_path / "r"))
    assert run.returncode == 2 and not (tmp_path / "r").exists(), run.stderr


def test_a_model_that_answers_nan_costs_its_commands(tmp_path: Path) -> None:
    path = nan_onnx(tmp_path / "nan.onnx", OBS.size, 2)
    doc = with_policy({"path": str(path), "observation": OBS.model_dump()})
    sim, outcome = run_inprocess(parse_scenario(doc))
    assert outcome.status == "completed"
    assert outcome.metrics["commands_dropped"] == sim.ticks * sim.n
    assert np.all(sim.trajectory()["control"] == 0.0)  # the miss policy: hold (nothing yet)


def test_an_onnx_policy_runs_as_its_numpy_mlp_to_rounding(tmp_path: Path) -> None:
    """float64 ONNX against the NumPy MLP in closed loop (the agreement docs/learning.md
    states)."""
    mlp = random_mlp(OBS.size, seed=5)
    env = te.parallel_env(short("unicycle_rendezvous", 5.0), observation=OBS, action=ACT,
                          terminate_on=())
    expected, _ = rollout(env, mlp.act, 3)
    path = te.save_onnx(tmp_path / "p.onnx", mlp.layers, observation=OBS, action=ACT)
    sim, outcome = run_inprocess(parse_scenario(policy_document(env, path)))
    got = sim.trajectory()
    assert outcome.metrics["commands_dropped"] == 0
    assert np.abs(got["pose"] - expected["pose"]).max() < 1e-9


def test_the_policy_is_listed_with_its_params() -> None:
    out = tether("controllers", "--json")
    assert out.returncode == 0, out.stderr
    listed = json.loads(out.stdout)
    assert "path" in json.dumps(listed["policy"])
