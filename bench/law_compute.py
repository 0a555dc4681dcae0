"""Control-law cost in process: each law against the seed's explicit composition and RNEA."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from bench.stats import interleaved, per_round_ratio, summary
from bench.subjects import SUBJECTS
from jointctl_ros.core.laws import LAWS, make_law
from jointctl_ros.core.model import RobotModel
from jointctl_ros.core.reference import Reference

State = tuple[np.ndarray, np.ndarray, Reference]


def _states(model: RobotModel, count: int, seed: int = 0) -> list[State]:
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(count):
        q = model.random_configuration(rng)
        dq = rng.uniform(-1.0, 1.0, model.n)
        ref = Reference(
            model.random_configuration(rng),
            rng.uniform(-1, 1, model.n),
            rng.uniform(-3, 3, model.n),
        )
        states.append((q, dq, ref))
    return states


def _seed_form(name: str, model: RobotModel, gains: dict[str, np.ndarray]) -> Callable | None:
    """The seed's composition for law ``name`` (fresh arrays every call, as written there);
    None for a law the seed does not write out (it is timed against RNEA only)."""
    B, C, g = model.B, model.C, model.g
    if name == "pd_gravity":
        KP, KD = np.diag(gains["kp"]), np.diag(gains["kd"])

        def pd_gravity(q: np.ndarray, dq: np.ndarray, ref: Reference) -> np.ndarray:
            return g(q) + KP @ (ref.q - q) + KD @ (ref.dq - dq)

        return pd_gravity
    if name == "inverse_dynamics":
        w, z = gains["omega"], gains["zeta"]
        KP, KD = np.diag(w * w), np.diag(2.0 * z * w)

        def inverse_dynamics(q: np.ndarray, dq: np.ndarray, ref: Reference) -> np.ndarray:
            y = ref.ddq + KP @ (ref.q - q) + KD @ (ref.dq - dq)
            return B(q) @ y + C(q, dq) @ dq + g(q)

        return inverse_dynamics
    if name == "impedance":
        M_d = np.diag(gains["inertia"])
        D_d, K_d = np.diag(gains["damping"]), np.diag(gains["stiffness"])

        def impedance(q: np.ndarray, dq: np.ndarray, ref: Reference) -> np.ndarray:
            e, v = q - ref.q, dq - ref.dq
            y = ref.ddq + np.linalg.solve(M_d, K_d @ (-e) - D_d @ v)
            return B(q) @ y + C(q, dq) @ dq + g(q)

        return impedance
    return None


def _timed_batch(call: Callable[[], Any], calls: int) -> Callable[[], float]:
    """A measurement: run ``call`` (which itself loops over the states) and return ns/call."""
    clock = time.perf_counter_ns

    def measure() -> float:
        t0 = clock()
        call()
        return (clock() - t0) / calls

    return measure


def candidates(
    model: RobotModel, laws: tuple[str, ...], states: list[State], repeat: int
) -> dict[str, Callable[[], float]]:
    """Timed batch functions by candidate name.

    Candidates, measured in the same rounds (bench.stats.interleaved):

    * ``<law>``: ``law.compute_into(q, q̇, ref, out)``, the law computing its own errors as
      the seed's form does (the controller passes the errors it already has, two numpy calls
      less);
    * ``seed:<law>``: the seed's explicit form, B(q), C(q, q̇), g(q) computed separately by
      ``model.B``, ``model.C``, ``model.g`` and composed with diagonal gain matrices as in
      the seed's snippet (impedance with ``np.linalg.solve(M_d, ...)``);
    * ``rnea``: one bare ``pin.rnea`` on preallocated arrays, the floor of any law that
      needs the full dynamics.

    A sample is the mean time per call over one batch (all test states once, several times);
    the batch keeps the timer's own cost (~0.1 µs) out of a ~5 µs call.
    """
    out = np.empty(model.n)
    calls = len(states) * repeat
    batch = states * repeat
    found: dict[str, Callable[[], float]] = {}

    pm = model.pinocchio_model
    pdata = pm.createData()
    rnea = pin.rnea
    bare = [
        (np.ascontiguousarray(q), np.ascontiguousarray(dq), ref.ddq.copy()) for q, dq, ref in batch
    ]

    def run_rnea() -> None:
        for q, dq, y in bare:
            rnea(pm, pdata, q, dq, y)

    found["rnea"] = _timed_batch(run_rnea, calls)
    for name in laws:
        law = make_law(name, model)
        compute_into = law.compute_into

        def run_law(compute_into: Callable = compute_into) -> None:
            for q, dq, ref in batch:
                compute_into(q, dq, ref, out)

        found[name] = _timed_batch(run_law, calls)
        seed = _seed_form(name, model, law.gains())
        if seed is None:
            continue

        # The seed form is ~10x slower: one pass over the states per sample.
        def run_seed(seed: Callable = seed) -> None:
            for q, dq, ref in states:
                seed(q, dq, ref)

        # The two forms must agree before their times mean anything.
        for q, dq, ref in states:
            np.testing.assert_allclose(law.compute(q, dq, ref), seed(q, dq, ref), atol=1e-8)
        found[f"seed:{name}"] = _timed_batch(run_seed, len(states))
    return found


def measure_subject(
    subject: str, rounds: int, laws: tuple[str, ...] = tuple(LAWS), repeat: int = 8
) -> dict[str, Any]:
    """Per-call cost [µs] of every candidate on ``subject``, with the ratios per round."""
    model = SUBJECTS[subject].model()
    states = _states(model, 16)
    found = candidates(model, laws, states, repeat)
    for measure in found.values():  # warm-up: caches, lazily bound code
        measure()
    enabled = gc.isenabled()
    gc.disable()  # the laws allocate nothing; the collector would only add noise
    try:
        samples = interleaved(found, rounds)
    finally:
        if enabled:
            gc.enable()
    result: dict[str, Any] = {
        "subject": subject,
        "dof": model.n,
        "rounds": rounds,
        "us": {name: summary(s, 1e-3) for name, s in samples.items()},
        "speedup_vs_seed": {},
        "ratio_vs_rnea": {},
    }
    for name in laws:
        if f"seed:{name}" in samples:
            result["speedup_vs_seed"][name] = per_round_ratio(samples, f"seed:{name}", name)
        result["ratio_vs_rnea"][name] = per_round_ratio(samples, name, "rnea")
    return result


def run(subjects: tuple[str, ...], rounds: int) -> dict[str, Any]:
    return {name: measure_subject(name, rounds) for name in subjects}


if __name__ == "__main__":
    import json

    print(json.dumps(run(("iiwa", "panda"), 200), indent=1))
