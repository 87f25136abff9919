"""The blind family: predictors of the plan from speed and command alone (docs/ARCHITECTURE.md,
The blind control). A control is only as strong as the best model of its kind, so the blind row
is the member, with its hyper-parameter, that scene-grouped cross-validation on the source's
train split finds best (never a val split):

    polyD  per command, every waypoint coordinate a polynomial of degree D in speed (least squares)
    knnK   per command, the mean plan of the K training frames nearest in speed
    mlpH   one MLP on (speed / 10, one-hot command), H hidden units x 2, Adam on the L1 of the plan
           (the Ego-MLP of Li et al., CVPR 2024, "Is Ego Status All You Need...", without history)

A command with too few frames falls back as fit_poly says (polynomials), to all its frames
(K larger than the command's count) or to every command's frames (no frame of that command).
Every member predicts with numpy from a JSON state, which the blind stage stores.
"""
from __future__ import annotations

import re

import numpy as np

from selfd.data.schema import COMMANDS
from selfd.errors import SelfdError

SPEED_SCALE = 10.0  # m/s: the MLP's speed input is speed / SPEED_SCALE
MLP_STEPS, MLP_LR = 1500, 1e-2


def parse(candidate: str) -> tuple[str, int]:
    """"knn20" -> ("knn", 20)."""
    found = re.fullmatch(r"(poly|knn|mlp)(\d+)", candidate)
    if not found:
        raise SelfdError(f"blind candidate {candidate!r}: expected polyD, knnK or mlpH (e.g. poly1, knn20, mlp64)")
    return found[1], int(found[2])


def _powers(speed: np.ndarray, terms: int) -> np.ndarray:
    return np.asarray(speed, np.float64)[:, None] ** np.arange(terms)


def fit_poly(speed: np.ndarray, targets: np.ndarray, degree: int, samples_per_term: int) -> np.ndarray:
    """Least-squares coefficients (degree + 1, D) of targets (n, D) on 1, s, .., s^degree; the
    terms beyond n // samples_per_term (at least 1) are left at 0."""
    terms = int(np.clip(len(speed) // max(samples_per_term, 1), 1, degree + 1))
    coef = np.zeros((degree + 1, targets.shape[1]))
    coef[:terms] = np.linalg.lstsq(_powers(speed, terms), targets, rcond=None)[0]
    return coef


def _per_command(commands: np.ndarray, fit_rows):
    """{command name: fit_rows(mask)}, a command without frames given every command's fit."""
    pooled = fit_rows(np.ones(len(commands), bool))
    return {name: fit_rows(commands == c) if (commands == c).any() else pooled for c, name in enumerate(COMMANDS)}


def _fit_mlp(speeds: np.ndarray, commands: np.ndarray, flat: np.ndarray, hidden: int, seed: int) -> dict:
    import torch  # only this member needs it
    g = torch.Generator().manual_seed(seed)
    x = torch.tensor(_mlp_input(speeds, commands), dtype=torch.float32)
    y = torch.tensor(flat, dtype=torch.float32)
    sizes = [x.shape[1], hidden, hidden, y.shape[1]]
    layers = [torch.nn.Linear(a, b) for a, b in zip(sizes, sizes[1:])]
    for layer in layers:  # torch's default init, drawn from our generator
        bound = 1 / np.sqrt(layer.in_features)
        torch.nn.init.uniform_(layer.weight, -bound, bound, generator=g)
        torch.nn.init.uniform_(layer.bias, -bound, bound, generator=g)
    net = torch.nn.Sequential(layers[0], torch.nn.ReLU(), layers[1], torch.nn.ReLU(), layers[2])
    opt = torch.optim.Adam(net.parameters(), lr=MLP_LR)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, MLP_STEPS)
    for _ in range(MLP_STEPS):  # full batch: a few thousand frames
        opt.zero_grad()
        (net(x) - y).abs().mean().backward()
        opt.step()
        sched.step()
    return {"layers": [[layer.weight.detach().double().tolist(), layer.bias.detach().double().tolist()]
                       for layer in layers]}


def _mlp_input(speeds: np.ndarray, commands: np.ndarray) -> np.ndarray:
    return np.column_stack([np.asarray(speeds, np.float64) / SPEED_SCALE, np.eye(len(COMMANDS))[commands]])


def fit_member(candidate: str, speeds, commands, flat, samples_per_term: int = 10, seed: int = 0) -> dict:
    """The JSON state of one member fit on (n,) speeds, (n,) commands, (n, D) flat plans."""
    kind, value = parse(candidate)
    speeds, commands, flat = np.asarray(speeds, np.float64), np.asarray(commands), np.asarray(flat, np.float64)
    if not len(speeds):
        raise SelfdError("blind: no labelled samples to fit on")
    if kind == "poly":
        fits = _per_command(commands, lambda m: fit_poly(speeds[m], flat[m], value, samples_per_term).tolist())
        return {"candidate": candidate, "commands": fits}
    if kind == "knn":
        fits = _per_command(commands, lambda m: {"speeds": speeds[m].tolist(), "plans": flat[m].tolist()})
        return {"candidate": candidate, "commands": fits}
    return {"candidate": candidate, **_fit_mlp(speeds, commands, flat, value, seed)}


def predict(state: dict, speeds, commands) -> np.ndarray:
    """(n, D) flat plans of a fit_member state for (n,) speeds and commands."""
    kind, value = parse(state["candidate"])
    speeds, commands = np.asarray(speeds, np.float64), np.asarray(commands)
    if kind == "mlp":
        h = _mlp_input(speeds, commands)
        for i, (w, b) in enumerate(state["layers"]):
            h = h @ np.asarray(w).T + np.asarray(b)
            h = np.maximum(h, 0) if i < len(state["layers"]) - 1 else h
        return h
    fits = state["commands"]
    width = len(fits[COMMANDS[0]][0]) if kind == "poly" else len(fits[COMMANDS[0]]["plans"][0])
    out = np.zeros((len(speeds), width))
    for c, name in enumerate(COMMANDS):
        rows = commands == c
        if kind == "poly":
            out[rows] = _powers(speeds[rows], len(fits[name])) @ np.asarray(fits[name])
        else:
            out[rows] = _knn(np.asarray(fits[name]["speeds"]), np.asarray(fits[name]["plans"]), speeds[rows], value)
    return out


def _knn(train_speeds: np.ndarray, plans: np.ndarray, speeds: np.ndarray, k: int) -> np.ndarray:
    """The mean plan of the k training frames nearest in speed (ties: the lower index first)."""
    k = min(k, len(train_speeds))
    near = np.argsort(np.abs(speeds[:, None] - train_speeds[None, :]), axis=1, kind="stable")[:, :k]
    return plans[near].mean(1)


def folds_of(scenes, folds: int, seed: int = 0) -> np.ndarray:
    """A fold index per frame, min(folds, scenes) folds: whole scenes to a fold (neighbouring
    frames of a scene are near copies, so frame-level folds would let a member learn the answer
    from the next frame)."""
    names, inverse = np.unique(np.asarray(scenes).astype(str), return_inverse=True)
    order = np.random.default_rng(seed).permutation(len(names))
    return (np.argsort(order) % min(folds, len(names)))[inverse]


def cv_ade(candidate: str, speeds, commands, waypoints, fold: np.ndarray, samples_per_term: int, seed: int) -> float:
    """Mean ADE (m) of the member on each fold's frames, fit on the other folds'."""
    flat = waypoints.reshape(len(waypoints), -1)
    errors = np.zeros(len(speeds))
    for f in np.unique(fold):
        held = fold == f
        state = fit_member(candidate, speeds[~held], commands[~held], flat[~held], samples_per_term, seed)
        pred = predict(state, speeds[held], commands[held]).reshape(waypoints[held].shape)
        errors[held] = np.linalg.norm(pred - waypoints[held], axis=-1).mean(-1)
    return float(errors.mean())


def select(candidates: list[str], speeds, commands, waypoints, scenes, folds: int = 5,
           samples_per_term: int = 10, seed: int = 0) -> dict:
    """The member with the lowest cross-validated ADE, refit on every frame:
    {"chosen", "cv": {candidate: ADE (NaN: a single scene, no cross-validation)}, "state", "horizon"}."""
    speeds, commands = np.asarray(speeds, np.float64), np.asarray(commands)
    waypoints = np.asarray(waypoints, np.float64)
    if not len(speeds):
        raise SelfdError("blind: no labelled samples to fit on")
    fold = folds_of(scenes, folds, seed)
    if len(set(fold)) < 2:  # one scene (a smoke-sized split): nothing to hold out, the simplest member
        cv, chosen = {c: float("nan") for c in candidates}, candidates[0]
    else:
        cv = {c: cv_ade(c, speeds, commands, waypoints, fold, samples_per_term, seed) for c in candidates}
        chosen = min(cv, key=cv.get)  # the first on a tie: candidates are listed simplest first
    state = fit_member(chosen, speeds, commands, waypoints.reshape(len(speeds), -1), samples_per_term, seed)
    return {"chosen": chosen, "cv": cv, "state": state, "horizon": waypoints.shape[1]}
