"""Policies as files: the NumPy MLP (``save_mlp``, ``.npz``) and ONNX models (through
onnxruntime), loaded alike by :func:`load_policy`.

**The MLP** is ``layers = [(W0, b0), (W1, b1), ...]`` with ``W`` of shape (inputs,
outputs): ``h = tanh(h @ W + b)`` between layers, the last layer linear. Its forward pass
adds the products one input at a time, ``z = b + x[0] W[0] + x[1] W[1] + ...``, elementwise
in float64, rather than through BLAS, whose kernels sum in an order that depends on the
batch's size: so each row's output is the same bits whether it is computed alone (an
agent process), in a host's batch or in the environment's batch of every agent.

A ``.npz`` holds ``format`` ("tether-mlp-1"), ``W0, b0, ...`` (float64) and ``meta``, a
JSON text with the ``observation`` and ``action`` the policy was trained with (when
given to ``save_mlp``); the ``policy`` controller reads them from there.

**ONNX**: one input (batch, observation size), one output (batch, action size), float32
or float64, run on the CPU provider with one thread, one row per call (so that an
agent's action does not depend on who else is in the batch either). ``save_onnx``
builds an MLP as an ONNX graph without torch (needs the ``onnx`` package); its
metadata ``tether`` holds the same JSON as the ``.npz``'s ``meta``.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tether_core.errors import InputError

FORMAT = "tether-mlp-1"
MAX_LAYERS = 64
LEARN_EXTRA = ("bash deploy/install.sh learn (in a checkout), or pip install "
               "'tether-cosim[learn]'")
# opset 17 and IR 8: what onnxruntime has long loaded (the onnx package's defaults may
# be newer than the runtime's).
ONNX_OPSET, ONNX_IR = 17, 8

Layers = Sequence[tuple[Any, Any]]


class LoadedPolicy(Protocol):
    """What the controller and the environment's users run: rows in, rows out."""

    path: str
    in_size: int | None  # None: not known until run
    out_size: int | None
    meta: dict[str, Any]

    def act(self, x: np.ndarray) -> np.ndarray:
        """Outputs (n, out) float64 of observations (n, in) float64."""


class MLP:
    """A tanh MLP with a linear output; row-independent float64 arithmetic."""

    def __init__(self, layers: Layers, meta: dict[str, Any] | None = None,
                 path: str = "") -> None:
        self.layers = _checked_layers(layers, path or "the MLP")
        self.meta = dict(meta or {})
        self.path = path
        self.in_size: int | None = self.layers[0][0].shape[0]
        self.out_size: int | None = self.layers[-1][0].shape[1]

    @property
    def sizes(self) -> list[int]:
        return [self.layers[0][0].shape[0], *(w.shape[1] for w, _ in self.layers)]

    def act(self, x: np.ndarray) -> np.ndarray:
        h = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=np.float64)))
        if h.ndim != 2 or h.shape[1] != self.in_size:
            raise ValueError(f"the MLP takes rows of {self.in_size} numbers, got shape "
                             f"{h.shape}")
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            z = np.empty((h.shape[0], w.shape[1]))
            z[:] = b
            for k in range(w.shape[0]):  # one input at a time: the same sums for any batch
                z += h[:, k : k + 1] * w[k]
            h = np.tanh(z) if i < last else z
        return h

    __call__ = act

    def flat(self) -> np.ndarray:
        """Every weight and bias in one vector (W0, b0, W1, b1, ..., row-major)."""
        return np.concatenate([p.ravel() for layer in self.layers for p in layer])

    @classmethod
    def from_flat(cls, theta: np.ndarray, sizes: Sequence[int]) -> MLP:
        """The MLP of layer sizes ``sizes`` (inputs, hidden..., outputs) whose parameters
        are ``theta`` (as :meth:`flat` lays them out)."""
        layers, at = [], 0
        theta = np.asarray(theta, dtype=np.float64)
        for n_in, n_out in itertools.pairwise(sizes):
            w = theta[at : at + n_in * n_out].reshape(n_in, n_out)
            at += n_in * n_out
            layers.append((w, theta[at : at + n_out]))
            at += n_out
        if at != len(theta):
            raise ValueError(f"{len(theta)} parameters for sizes {list(sizes)}, which take {at}")
        return cls(layers)


def n_params(sizes: Sequence[int]) -> int:
    return sum(i * o + o for i, o in itertools.pairwise(sizes))


def _checked_layers(layers: Layers, what: str) -> list[tuple[np.ndarray, np.ndarray]]:
    out: list[tuple[np.ndarray, np.ndarray]] = []
    if not 1 <= len(layers) <= MAX_LAYERS:
        raise InputError(f"{what}: an MLP has 1 to {MAX_LAYERS} layers, not {len(layers)}.")
    for i, (w, b) in enumerate(layers):
        w = np.array(w, dtype=np.float64, order="C")
        b = np.array(b, dtype=np.float64).reshape(-1)
        if w.ndim != 2 or b.shape != (w.shape[1],) or 0 in w.shape:
            raise InputError(f"{what}: layer {i} has W of shape {w.shape} and b of shape "
                             f"{b.shape}; W must be (inputs, outputs) and b (outputs,).")
        if out and out[-1][0].shape[1] != w.shape[0]:
            raise InputError(f"{what}: layer {i} takes {w.shape[0]} inputs, and layer {i - 1} "
                             f"gives {out[-1][0].shape[1]}.")
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise InputError(f"{what}: layer {i} holds a NaN or an infinity.")
        w.flags.writeable = False
        b.flags.writeable = False
        out.append((w, b))
    return out


def save_mlp(path: str | Path, layers: Layers, *, observation: Any = None,
             action: Any = None) -> Path:
    """Write an MLP as a ``.npz`` (``path`` gets the suffix if it has none); with the
    ``observation`` and ``action`` (tether.envs.Observation, Action) it was trained with,
    which the ``policy`` controller then uses unless the scenario says otherwise."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    checked = _checked_layers(layers, str(path))
    arrays: dict[str, np.ndarray] = {"format": np.array(FORMAT), "meta": np.array(
        json.dumps(_meta(observation, action), sort_keys=True))}
    for i, (w, b) in enumerate(checked):
        arrays[f"W{i}"], arrays[f"b{i}"] = w, b
    savez: Any = np.savez  # (numpy's stubs take the keywords for its own flag)
    with open(path, "wb") as f:
        savez(f, **arrays)
    return path


def _meta(observation: Any, action: Any) -> dict[str, Any]:
    out = {}
    if observation is not None:
        out["observation"] = observation.model_dump(mode="json")
    if action is not None:
        out["action"] = action.model_dump(mode="json")
    return out


def load_mlp(path: str | Path) -> MLP:
    """The MLP of a ``.npz`` written by :func:`save_mlp` (InputError naming the problem)."""
    shown = str(path)
    try:
        with np.load(_existing(path), allow_pickle=False) as data:
            files = set(data.files)
            if "format" not in files or str(data["format"]) != FORMAT:
                raise InputError(f"{shown} is not a policy written by tether.envs.save_mlp (no "
                                 f"format {FORMAT!r} in it).")
            count = sum(1 for name in files if name.startswith("W"))
            layers = [(data[f"W{i}"], data[f"b{i}"]) for i in range(count)]
            meta = json.loads(str(data["meta"])) if "meta" in files else {}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{shown} cannot be read as a policy .npz: {exc}") from None
    if not isinstance(meta, dict):
        raise InputError(f"{shown}: its meta is not a JSON object.")
    return MLP(layers, meta, shown)


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        where = "" if p.is_absolute() else f" (relative paths are read from the current " \
                                            f"directory, {os.getcwd()})"
        raise InputError(f"The policy file {path} does not exist{where}.")
    return p


class OnnxPolicy:
    """An ONNX model run by onnxruntime: CPU, one thread, one row per call."""

    def __init__(self, path: str | Path) -> None:
        ort = _onnxruntime()
        shown = str(path)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(_existing(path)), sess_options=options,
                                                providers=["CPUExecutionProvider"])
        except InputError:
            raise
        except Exception as exc:  # onnxruntime's own errors have no common base
            raise InputError(f"{shown} cannot be loaded by onnxruntime: {exc}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) < 1:
            raise InputError(f"{shown}: a policy model has one input (the observation) and "
                             f"an output (the action); this one has {len(inputs)} inputs and "
                             f"{len(outputs)} outputs.")
        self.input, self.output = inputs[0].name, outputs[0].name
        types = {"tensor(float)": np.float32, "tensor(double)": np.float64}
        if inputs[0].type not in types:
            raise InputError(f"{shown}: its input is {inputs[0].type}; a policy takes float "
                             "or double.")
        self.dtype = types[inputs[0].type]
        self.path = shown
        self.in_size = _static(inputs[0].shape)
        self.out_size = _static(outputs[0].shape)
        text = self.session.get_modelmeta().custom_metadata_map.get("tether", "{}")
        try:
            meta = json.loads(text)
        except ValueError:
            meta = {}
        self.meta = meta if isinstance(meta, dict) else {}

    def act(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=np.float64)).astype(self.dtype)
        rows = [self._run(x[r : r + 1]) for r in range(len(x))]
        return np.concatenate(rows) if rows else np.zeros((0, self.out_size or 0))

    __call__ = act

    def _run(self, row: np.ndarray) -> np.ndarray:
        got = np.asarray(self.session.run([self.output], {self.input: row})[0])
        if got.ndim != 2 or got.shape[0] != 1:
            raise ValueError(f"the model {self.path} answered one row with an output of "
                             f"shape {got.shape}, not (1, actions)")
        return got.astype(np.float64)


def _static(shape: Sequence[Any]) -> int | None:
    """The size of a (batch, size) shape's second axis, if the model fixes it."""
    if len(shape) == 2 and isinstance(shape[1], int):
        return shape[1]
    return None


def _onnxruntime() -> Any:
    try:
        import onnxruntime
    except ImportError:
        raise InputError("ONNX policies need onnxruntime, which is in Tether's 'learn' "
                         f"extra: {LEARN_EXTRA}.") from None
    return onnxruntime


def load_policy(path: str | Path) -> LoadedPolicy:
    """A ``.npz`` MLP or an ``.onnx`` model, by the file's suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return load_mlp(path)
    if suffix == ".onnx":
        return OnnxPolicy(path)
    raise InputError(f"{path}: a policy is a .npz (tether.envs.save_mlp) or an .onnx "
                     f"model, not {suffix or 'a file without a suffix'}.")


def save_onnx(path: str | Path, layers: Layers, *, observation: Any = None,
              action: Any = None, dtype: type = np.float64) -> Path:
    """Write an MLP (tanh between layers, linear output) as an ONNX model of Gemm and
    Tanh nodes, float64 or float32, without torch (needs the ``onnx`` package)."""
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError:
        raise InputError("Building ONNX models needs the onnx package (pip install onnx); "
                         "running them needs onnxruntime only.") from None
    path = Path(path)
    checked = _checked_layers(layers, str(path))
    elem = TensorProto.DOUBLE if dtype == np.float64 else TensorProto.FLOAT
    x = helper.make_tensor_value_info("observation", elem, ["batch", checked[0][0].shape[0]])
    y = helper.make_tensor_value_info("action", elem, ["batch", checked[-1][0].shape[1]])
    nodes, weights, current = [], [], "observation"
    for i, (w, b) in enumerate(checked):
        weights += [numpy_helper.from_array(w.astype(dtype), f"W{i}"),
                    numpy_helper.from_array(b.astype(dtype), f"b{i}")]
        last = i == len(checked) - 1
        z = "action" if last else f"z{i}"
        nodes.append(helper.make_node("Gemm", [current, f"W{i}", f"b{i}"], [z]))
        if not last:
            nodes.append(helper.make_node("Tanh", [z], [f"h{i}"]))
            current = f"h{i}"
    graph = helper.make_graph(nodes, "tether_mlp", [x], [y], initializer=weights)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
                              producer_name="tether")
    model.ir_version = ONNX_IR
    helper.set_model_props(model, {"tether": json.dumps(_meta(observation, action),
                                                        sort_keys=True)})
    onnx.checker.check_model(model, full_check=True)
    path.write_bytes(model.SerializeToString())
    return path
