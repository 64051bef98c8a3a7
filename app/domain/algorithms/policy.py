"""Trained policies and their file format.

A policy file is a NumPy ``.npz`` archive:

- ``meta``: a JSON string with ``kind`` (``tabular`` | ``network``), ``algorithm``, ``reward``,
  ``bounds`` {x_min, x_max, y_min, y_max}, and for networks ``dueling``;
- tabular: ``q`` (ny, nx, 16) float64, Q-values per grid cell (row = y) and heading k
  (``theta = 2 pi k / 16``); a time-aware table is (nt, ny, nx, 16), and ``meta.time_bins``
  {origin, width} (s) maps a time to its bin (clamped to the first/last);
- network: ``w0, b0, w1, b1, ...`` the MLP layers (``w`` of shape (out, in), ReLU between),
  input = position normalised to [-1, 1] over the bounds; the dueling head stores the value
  stream as ``wv, bv`` and the advantage stream as ``wa, ba`` after the shared layers. A
  network trained on a time-varying field has a third input, the time normalised to [-1, 1]
  over ``meta.time_input`` {origin, span} (s; clamped outside), and ``w0`` of shape (hidden, 3).
  A network with LayerNorm (``pqn``) stores each hidden layer's gain and offset as ``ln_w0,
  ln_b0, ...``: after hidden layer n, ``h = (h - mean) / sqrt(var + 1e-5) * ln_wn + ln_bn``
  (mean and variance over the layer's units), then the ReLU.

Greedy actions need only NumPy, so the API can serve routes without torch.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FloatArray
from app.domain.navigation import kernels as k
from app.domain.navigation.paths import Trace
from app.domain.navigation.world import World

LAYER_NORM_EPS = 1e-5  # torch.nn.LayerNorm's default


def cell_index(bounds: Bounds, shape: tuple[int, int], positions: FloatArray) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Grid cell (row j, column i) of each position for a (ny, nx) grid over ``bounds``."""
    ny, nx = shape
    p = np.atleast_2d(positions)
    i = np.clip(((p[:, 0] - bounds.x_min) / bounds.width * nx).astype(np.int64), 0, nx - 1)
    j = np.clip(((p[:, 1] - bounds.y_min) / bounds.height * ny).astype(np.int64), 0, ny - 1)
    return j, i


def normalise(bounds: Bounds, positions: FloatArray) -> FloatArray:
    """Positions mapped to [-1, 1]^2 over the workspace: the networks' input."""
    p = np.atleast_2d(positions)
    lo = np.array([bounds.x_min, bounds.y_min])
    size = np.array([bounds.width, bounds.height])
    return (2.0 * (p - lo) / size - 1.0).astype(np.float32)


def network_input(bounds: Bounds, positions: FloatArray, times: FloatArray | None, clock: tuple[float, float] | None) -> FloatArray:
    """The networks' input (n, 2 | 3): ``normalise``d positions, and with a ``clock`` (origin, span) s
    the time mapped to [-1, 1] over it (clamped: a network knows nothing outside the times it trained on)."""
    xy = normalise(bounds, positions)
    if clock is None:
        return xy
    origin, span = clock
    t = np.broadcast_to(np.asarray(origin if times is None else times, dtype=np.float64), (xy.shape[0],))
    tau = np.clip(2.0 * (t - origin) / span - 1.0, -1.0, 1.0)
    return np.column_stack([xy, tau]).astype(np.float32)


@njit(cache=True, nogil=True)
def _greedy_tabular(w, q, nxc, nyc, bins, t0, starts, points, steps, effort, moved, reached, speeds, step_effort):  # type: ignore[no-untyped-def]
    """Greedy rollouts over a flat Q-table (nt * nyc * nxc, n_actions) from departure ``t0`` s; ties go to the lowest action, like argmax."""
    params = w.params
    for n in range(starts.shape[0]):
        x = starts[n, 0]
        y = starts[n, 1]
        points[n, 0, 0] = x
        points[n, 0, 1] = y
        elapsed = 0.0
        for t in range(int(params[k.P_MAX_STEPS])):
            now = k.step_start(params, t0, t, elapsed)
            s = k.state_index(params, bins, nxc, nyc, x, y, now)
            a = 0
            for b in range(1, q.shape[1]):
                if q[s, b] > q[s, a]:
                    a = b
            x, y, _r, e, blocked, rch, done = k.env_step_at(w, x, y, a, t, now, k.REWARD_ENERGY)
            elapsed += k.action_seconds(w, a)
            speeds[n, t] = w.dirs[a, 2]
            points[n, t + 1, 0] = x
            points[n, t + 1, 1] = y
            effort[n] += e
            step_effort[n, t] = e
            moved[n] += 0 if blocked else 1
            steps[n] = t + 1
            if done:
                reached[n] = rch
                break


@dataclass
class TabularPolicy:
    """Greedy over a Q-table (ny, nx, 16), or (nt, ny, nx, 16) with time bins, on a grid over ``bounds``."""

    q: FloatArray
    bounds: Bounds
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def bins(self) -> k.TimeBins:
        """The state's time axis (``tabular.time_bins``), as the kernels take it."""
        if self.q.ndim == 3:
            return k.NO_TIME_BINS
        bins = self.meta["time_bins"]
        return k.TimeBins(float(bins["origin"]), float(bins["width"]), int(self.q.shape[0]))

    @property
    def position_only(self) -> bool:
        return self.q.ndim == 3

    def time_bin(self, times: FloatArray) -> NDArray[np.int64]:
        b = self.bins
        return np.clip(((np.asarray(times) - b.origin) / b.width).astype(np.int64), 0, b.size - 1)

    def act(self, positions: FloatArray, times: FloatArray | None = None) -> NDArray[np.int64]:
        j, i = cell_index(self.bounds, self.q.shape[-3:-1], positions)
        if self.q.ndim == 3:
            return np.argmax(self.q[j, i], axis=1).astype(np.int64)
        b = self.time_bin(np.zeros(len(j)) if times is None else times)
        return np.argmax(self.q[b, j, i], axis=1).astype(np.int64)

    def greedy_trace(self, world: World, starts: FloatArray, departure: float) -> Trace:
        """``rollout`` in compiled code: about a microsecond per step instead of a NumPy round trip."""
        ny, nx = self.q.shape[-3:-1]
        trace = Trace.empty(starts.shape[0], world.max_steps)
        flat_q = np.ascontiguousarray(self.q.reshape(-1, self.q.shape[-1]))
        _greedy_tabular(world.arrays, flat_q, nx, ny, self.bins, float(departure), np.ascontiguousarray(starts), *trace)
        return trace

    def arrays(self) -> dict[str, np.ndarray]:
        return {"q": self.q}


@dataclass
class NetworkPolicy:
    """Greedy over an MLP's Q-values, evaluated in NumPy."""

    layers: list[tuple[FloatArray, FloatArray]]
    bounds: Bounds
    dueling: bool = False
    head: dict[str, FloatArray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    norms: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)
    """LayerNorm (gain, offset) of each hidden layer, or none."""

    @property
    def time_input(self) -> tuple[float, float] | None:
        """(origin, span) s of the time input, or None for a position-only network (every static-field one)."""
        time_input = self.meta.get("time_input")
        return None if time_input is None else (float(time_input["origin"]), float(time_input["span"]))

    @property
    def position_only(self) -> bool:
        return self.time_input is None

    def q_values(self, positions: FloatArray, times: FloatArray | None = None) -> FloatArray:
        """Q-values (n, 16) at ``positions`` (n, 2) m and ``times`` (n,) s (default: the time input's origin)."""
        h = network_input(self.bounds, positions, times, self.time_input).astype(np.float64)
        for n, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if n < len(self.norms):
                gain, offset = self.norms[n]
                h = (h - h.mean(axis=1, keepdims=True)) / np.sqrt(h.var(axis=1, keepdims=True) + LAYER_NORM_EPS) * gain + offset
            if self.dueling or n < len(self.layers) - 1:
                h = np.maximum(h, 0.0)
        if not self.dueling:
            return h
        value = h @ self.head["wv"].T + self.head["bv"]
        adv = h @ self.head["wa"].T + self.head["ba"]
        return value + adv - adv.mean(axis=1, keepdims=True)

    def act(self, positions: FloatArray, times: FloatArray | None = None) -> NDArray[np.int64]:
        return np.argmax(self.q_values(positions, times), axis=1).astype(np.int64)

    def arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for n, (w, b) in enumerate(self.layers):
            out[f"w{n}"], out[f"b{n}"] = w, b
        for n, (gain, offset) in enumerate(self.norms):
            out[f"ln_w{n}"], out[f"ln_b{n}"] = gain, offset
        out.update(self.head)
        return out


AnyPolicy = TabularPolicy | NetworkPolicy


def policy_to_bytes(policy: AnyPolicy) -> bytes:
    """Serialise to the documented ``.npz`` format."""
    kind = "tabular" if isinstance(policy, TabularPolicy) else "network"
    meta = {**policy.meta, "kind": kind, "bounds": policy.bounds.to_dict()}
    if isinstance(policy, NetworkPolicy):
        meta["dueling"] = policy.dueling
    buf = io.BytesIO()
    arrays: dict[str, Any] = {"meta": np.array(json.dumps(meta)), **policy.arrays()}
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def policy_from_bytes(data: bytes) -> AnyPolicy:
    """Load a policy written by ``policy_to_bytes``."""
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
        meta = json.loads(str(archive["meta"]))
        bounds = Bounds(**meta["bounds"])
        if meta["kind"] == "tabular":
            return TabularPolicy(np.asarray(archive["q"], dtype=np.float64), bounds, meta)
        n_layers = sum(1 for name in archive.files if name.startswith("w") and name[1:].isdigit())
        layers = [(archive[f"w{n}"].astype(np.float64), archive[f"b{n}"].astype(np.float64)) for n in range(n_layers)]
        head = {name: archive[name].astype(np.float64) for name in ("wv", "bv", "wa", "ba") if name in archive.files}
        n_norms = sum(1 for name in archive.files if name.startswith("ln_w"))
        norms = [(archive[f"ln_w{n}"].astype(np.float64), archive[f"ln_b{n}"].astype(np.float64)) for n in range(n_norms)]
        return NetworkPolicy(layers, bounds, bool(meta.get("dueling")), head, meta, norms)
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise InvalidInput("policy", f"not a FlowRoute policy file ({exc})") from exc


def save_policy(policy: AnyPolicy, path: Path) -> None:
    path.write_bytes(policy_to_bytes(policy))


def load_policy(path: Path) -> AnyPolicy:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InvalidInput("policy", f"cannot read {path}: {exc.strerror}") from exc
    return policy_from_bytes(data)
