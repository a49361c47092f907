"""Model files (JSON or NPZ, never pickle) and ONNX export of :class:`MLPSurrogate`.

JSON keeps every float exactly (Python writes the shortest repr that round-trips), so a
saved and reloaded model predicts bit-identical numbers. NPZ stores the arrays in binary and
the rest as a JSON string, and is read with ``allow_pickle=False``. Files are written to a
temporary name and renamed, so an interrupted save never leaves a half-written model.

The ONNX graph evaluates the same chain as :meth:`MLPSurrogate.predict` in float64:
``(x − x_lo)·gain − 1 → tanh(W1·+b1) → tanh(W2·+b2) → w3·+b3 → (·+1)·(y_hi−y_lo)/2 + y_lo``,
input ``x`` of shape (N, i) with the categorical inputs given as their codes (listed in the
model's metadata), output ``y`` of shape (N, 1).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from enginecal import __version__
from enginecal.surrogate import network as net
from enginecal.surrogate.domain import ValidityDomain
from enginecal.surrogate.mlp import MLPSurrogate

__all__ = ["FORMAT", "export_onnx", "load_model", "model_from_dict", "model_to_dict",
           "read_json_file", "save_model", "write_json_file"]

FORMAT = "enginecal.surrogate.mlp"
VERSION = 1
_ARRAYS = ("weights", "x_lo", "x_hi")


def model_to_dict(model: MLPSurrogate, extra: dict | None = None) -> dict:
    """Plain-data description of a fitted model (``extra``: metrics, provenance, …)."""
    if not hasattr(model, "weights_"):
        raise ValueError("model: not fitted: call fit before saving")
    return {
        "format": FORMAT, "version": VERSION, "enginecal_version": __version__,
        "structure": model.structure_, "hidden": list(model._hidden()),
        "inputs": list(model.feature_names_in_), "output": model.output_name_,
        "categories": {k: list(v) for k, v in model.categories_.items()},
        "x_lo": model.x_lo_.tolist(), "x_hi": model.x_hi_.tolist(),
        "y_lo": model.y_lo_, "y_hi": model.y_hi_, "weights": model.weights_.tolist(),
        "train_rmse": model.train_rmse_, "params": _jsonable(model.get_params()),
        "domain": model.domain_.to_dict(), "extra": extra or {},
    }


def _jsonable(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def model_from_dict(d: dict, source: str = "model") -> MLPSurrogate:
    """Rebuild a fitted model from :func:`model_to_dict` output (checked, one-line errors)."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise ValueError(f"{source}: format {got!r}: not an enginecal surrogate ({FORMAT!r})")
    if d.get("version") != VERSION:
        raise ValueError(f"{source}: version {d.get('version')!r}: this enginecal reads "
                         f"version {VERSION}")
    try:
        h1, h2 = (int(v) for v in d["hidden"])
        names = [str(n) for n in d["inputs"]]
        params = dict(d.get("params", {}))
        params["hidden"] = (h1, h2)
        m = MLPSurrogate(**params)
        m.feature_names_in_ = names
        m.n_features_in_ = len(names)
        m.categories_ = {str(k): [str(x) for x in v] for k, v in d["categories"].items()}
        m.output_name_ = str(d["output"])
        m.structure_ = str(d["structure"])
        m.x_lo_ = np.asarray(d["x_lo"], dtype=float)
        m.x_hi_ = np.asarray(d["x_hi"], dtype=float)
        m.y_lo_ = float(d["y_lo"])
        m.y_hi_ = float(d["y_hi"])
        m.weights_ = np.ascontiguousarray(d["weights"], dtype=float)
        m.train_rmse_ = float(d["train_rmse"])
        m.domain_ = ValidityDomain.from_dict(d["domain"])
        m.records_ = []
        m.extra_ = dict(d.get("extra", {}))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{source}: malformed model file: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
    n_p = net.n_parameters(len(names), h1, h2)
    if m.weights_.shape != (n_p,):
        raise ValueError(f"{source}: weights: {m.weights_.size} values: a {m.structure_} "
                         f"network has {n_p}")
    if m.x_lo_.shape != (len(names),) or m.x_hi_.shape != (len(names),):
        raise ValueError(f"{source}: x_lo/x_hi: need {len(names)} values each")
    return m


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json_file(path: str | Path, obj: dict) -> Path:
    """Write ``obj`` as indented JSON, atomically (temporary name, then rename)."""
    return _atomic_write(Path(path), lambda t: t.write_text(json.dumps(obj, indent=1)))


def read_json_file(path: str | Path, field: str, fmt: str | None = None,
                   what: str = "") -> dict:
    """A JSON object from ``path``; one-line errors name ``field``. With ``fmt`` the object's
    ``format`` must equal it (else "not an enginecal <what> file")."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{field}: {str(p)!r}: file not found")
    try:
        d = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{field}: {str(p)!r}: not valid JSON: {exc}") from None
    if fmt is not None and (not isinstance(d, dict) or d.get("format") != fmt):
        raise ValueError(f"{field}: {str(p)!r}: not an enginecal {what} file")
    return d


def save_model(model: MLPSurrogate, path: str | Path, extra: dict | None = None) -> Path:
    """Write ``MODEL.json`` or ``MODEL.npz`` (by extension) atomically."""
    p = Path(path)
    d = model_to_dict(model, extra if extra is not None else getattr(model, "extra_", None))
    ext = p.suffix.lower()
    if ext == ".json":
        return write_json_file(p, d)
    if ext == ".npz":
        arrays = {k: np.asarray(d.pop(k), dtype=float) for k in _ARRAYS}
        arrays["domain_points"] = np.asarray(d["domain"].pop("points"), dtype=float)
        meta = json.dumps(d)

        def write(t):
            with open(t, "wb") as fh:
                np.savez(fh, meta=np.array(meta), **arrays)
        return _atomic_write(p, write)
    raise ValueError(f"out: {str(p)!r}: unknown extension {ext!r}: use .json or .npz")


def load_model(path: str | Path) -> MLPSurrogate:
    """Read a model written by :func:`save_model` (JSON or NPZ)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"model: {str(p)!r}: file not found")
    ext = p.suffix.lower()
    if ext == ".json":
        return model_from_dict(read_json_file(p, "model"), f"model {str(p)!r}")
    if ext == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                d = json.loads(str(z["meta"]))
                for k in _ARRAYS:
                    d[k] = z[k].tolist()
                d["domain"]["points"] = z["domain_points"].tolist()
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"model: {str(p)!r}: not an enginecal NPZ model: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
        return model_from_dict(d, f"model {str(p)!r}")
    raise ValueError(f"model: {str(p)!r}: unknown extension {ext!r}: use .json or .npz")


def export_onnx(model: MLPSurrogate, path: str | Path, *, opset: int = 17) -> Path:
    """Write the network (normalisation included) as an ONNX model in float64."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    if not hasattr(model, "weights_"):
        raise ValueError("model: not fitted: call fit before exporting")
    h1, h2 = model._hidden()
    n_in = model.n_features_in_
    W1, b1, W2, b2, w3, b3 = (np.asarray(a, dtype=np.float64) for a in
                              net.unpack(model.weights_, n_in, h1, h2))
    half = (model.y_hi_ - model.y_lo_) / 2.0
    inits = {
        "x_lo": model.x_lo_.astype(np.float64), "x_gain": model._x_gain.astype(np.float64),
        "one": np.array([1.0]), "W1T": W1.T.copy(), "b1": b1.copy(), "W2T": W2.T.copy(),
        "b2": b2.copy(), "w3": w3.reshape(h2, 1).copy(), "b3": b3.copy(),
        "y_half": np.array([half]), "y_lo": np.array([model.y_lo_]),
    }
    N = helper.make_node
    nodes = [
        N("Sub", ["x", "x_lo"], ["xc"]), N("Mul", ["xc", "x_gain"], ["xs"]),
        N("Sub", ["xs", "one"], ["xn"]),
        N("MatMul", ["xn", "W1T"], ["a1m"]), N("Add", ["a1m", "b1"], ["a1"]),
        N("Tanh", ["a1"], ["z1"]),
        N("MatMul", ["z1", "W2T"], ["a2m"]), N("Add", ["a2m", "b2"], ["a2"]),
        N("Tanh", ["a2"], ["z2"]),
        N("MatMul", ["z2", "w3"], ["ynm"]), N("Add", ["ynm", "b3"], ["yn"]),
        N("Add", ["yn", "one"], ["yp"]), N("Mul", ["yp", "y_half"], ["ys"]),
        N("Add", ["ys", "y_lo"], ["y"]),
    ]
    graph = helper.make_graph(
        nodes, f"enginecal_{model.output_name_}_{model.structure_}",
        [helper.make_tensor_value_info("x", TensorProto.DOUBLE, ["N", n_in])],
        [helper.make_tensor_value_info("y", TensorProto.DOUBLE, ["N", 1])],
        initializer=[numpy_helper.from_array(v, k) for k, v in inits.items()])
    m = helper.make_model(graph, producer_name="enginecal", producer_version=__version__,
                          opset_imports=[helper.make_opsetid("", opset)])
    helper.set_model_props(m, {
        "inputs": ",".join(model.feature_names_in_), "output": model.output_name_,
        "structure": model.structure_,
        "categories": json.dumps({k: list(v) for k, v in model.categories_.items()}),
    })
    onnx.checker.check_model(m)
    return _atomic_write(Path(path), lambda t: onnx.save_model(m, str(t)))
