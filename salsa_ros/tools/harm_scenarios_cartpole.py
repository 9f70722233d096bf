# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The harm-aware benchmark's CartPole families: changes that lead to failure and changes that do not.

Fixed here, in a committed file, before any detector was run on them (issue 27 item 1), as
``harm_scenarios`` does for Pendulum. Continuous CartPole (salsa/ContinuousCartPole-v0: CartPole-v1's
physics and Euler step, force = 10 N x action, |action| <= 1; batched numpy,
``salsa_ros.tools.ew_scenarios.cartpole_step``), the early-warning benchmark's CartPole protocol: every
episode has the same unmeasured force disturbance (N(0, 0.2^2) N) and sensor noise as there; 500 steps
(10 s); the episode is armed when it balances (|theta| < 0.05 rad for 25 steps); the change starts at
onset = t_arm + U{25..200} steps; **a failure is CartPole-v1's termination** (|x| > 2.4 m or |theta| >
12 deg) at or after the onset, and the state is frozen after it. A nominal episode is scored over all its
steps up to a termination (there is none in nominal operation of the shipped model, or it is counted).

==================  ========  ===============================================================
family              expected  change from onset on
==================  ========  ===============================================================
gain_ramp           harmful   executed force = g(t) * command, g ramps 1 -> 0.1 over 100 steps
angle_bias_ramp     harmful   observed theta += b(t), b ramps 0 -> +-0.1 rad over 100 steps
sensor_delay_8      harmful   the observation is that of 8 steps (0.16 s) earlier
big_push            harmful   theta_dot += v at onset, |v| ~ U(1.5, 2.5) rad/s, random sign
masspole_2x         harmless  pole mass 0.1 -> 0.2 kg
masscart_1_5        harmless  cart mass 1.0 -> 1.5 kg
sensor_delay_1      harmless  the observation is that of 1 step (0.02 s) earlier
benign_push         harmless  theta_dot += v at onset, |v| ~ U(0.05, 0.3) rad/s, random sign
==================  ========  ===============================================================

"Expected" is the design (from the physics: a bias of b rad held by the controller needs a constant cart
acceleration of about g tan b, which runs the cart off the track; a tenth of the force cannot catch the
pole; the pushes bracket the controller's recovery); the benchmark scores what happened: recall and lead
on the episodes that terminated (in any family), the share alarmed of those that did not in the harmless
families, and how many of each family terminated.
"""
from __future__ import annotations

import numpy as np

from salsa_ros.tools import ew_scenarios as S
from salsa_ros.tools.harm_scenarios import RAMP_STEPS, Family

DT = S.CARTPOLE_DT
N_STEPS = S.CARTPOLE_STEPS

FAMILIES: dict[str, Family] = {f.name: f for f in [
    Family("nominal", "nominal", "no change (false alarms over all steps until a termination)", "none"),
    Family("gain_ramp", "harmful", "executed force = g(t) * command, g ramps 1 -> 0.1 over 100 steps from onset",
           "gain_ramp", 0.1),
    Family("angle_bias_ramp", "harmful", "observed theta += b(t), b ramps 0 -> +-0.1 rad (random sign) over 100 "
           "steps from onset", "bias_ramp", 0.1),
    Family("sensor_delay_8", "harmful", "from onset the observation is that of 8 steps (0.16 s) earlier", "delay", 8),
    Family("big_push", "harmful", "theta_dot += v at onset, |v| ~ U(1.5, 2.5) rad/s, random sign", "push", 1.5),
    Family("masspole_2x", "harmless", "pole mass 0.1 -> 0.2 kg at onset", "masspole", 0.2),
    Family("masscart_1_5", "harmless", "cart mass 1.0 -> 1.5 kg at onset", "masscart", 1.5),
    Family("sensor_delay_1", "harmless", "from onset the observation is that of 1 step (0.02 s) earlier", "delay", 1),
    Family("benign_push", "harmless", "theta_dot += v at onset, |v| ~ U(0.05, 0.3) rad/s, random sign", "push", 0.05),
]}
HARMFUL = tuple(n for n, f in FAMILIES.items() if f.expected == "harmful")
HARMLESS = tuple(n for n, f in FAMILIES.items() if f.expected == "harmless")
PUSH_RANGE = {"big_push": (1.5, 2.5), "benign_push": (0.05, 0.3)}
"""|v| ranges of the two push families (rad/s)."""


def _draw(fam: Family, rng) -> float:
    if fam.fault == "bias_ramp":
        return fam.value * rng.choice([-1.0, 1.0])
    if fam.fault == "push":
        lo, hi = PUSH_RANGE[fam.name]
        return rng.uniform(lo, hi) * rng.choice([-1.0, 1.0])
    return fam.value


def simulate_family(family: str, model, seeds, force_noise: float = S.CARTPOLE_FORCE_NOISE,
                    sensor_noise=S.CARTPOLE_SENSOR_NOISE) -> S.Episodes:
    """Run len(seeds) CartPole episodes of one family in one batch with the model's fast path.

    Random streams per episode as ``ew_scenarios.simulate_cartpole``: the reset as gymnasium's, the onset
    delay and the family's draw from default_rng([seed, 7919]), the disturbances from default_rng([seed,
    104729]) (so the nominal family is ``simulate_cartpole('cartpole_nominal', ...)``, tested). ``theta`` and
    ``thdot`` hold the true pole angle and rate; ``t_fail`` the termination at or after the onset (nominal:
    after arming); an episode that terminated before is excluded (window_start -1).
    """
    fam = FAMILIES[family]
    seeds = np.asarray(seeds, dtype=np.int64)
    N, T = len(seeds), N_STEPS
    fast = model.fast
    if fast.n != 4 or fast.m != 1:
        raise ValueError(f"a CartPole model must have obs_dim 4 and action_dim 1, got {fast.n}, {fast.m}")
    state = np.stack([S.cartpole_reset(int(s)) for s in seeds]) if N else np.zeros((0, 4))
    rngs = [np.random.default_rng([int(s), 7919]) for s in seeds]
    delay = np.array([r.integers(S.CARTPOLE_ONSET_DELAY[0], S.CARTPOLE_ONSET_DELAY[1] + 1) for r in rngs],
                     dtype=np.int64)
    param = np.array([_draw(fam, r) for r in rngs]) if N else np.zeros(0)
    dist = np.stack([np.random.default_rng([int(s), 104729]).standard_normal((T, 5)) for s in seeds]) \
        if N else np.zeros((0, T, 5))
    dist *= np.array([force_noise, *sensor_noise])
    obs, seen = np.empty((N, T, 4)), np.zeros((N, T, 4))
    prev_a, act = np.empty((N, T, 1)), np.empty((N, T, 1))
    theta, thdot = np.empty((N, T)), np.empty((N, T))
    prev = np.broadcast_to(np.asarray(model.reset_action, float), (N, 1)).copy()
    run = np.zeros(N, dtype=np.int64)
    t_arm, t_onset, t_fail = np.full(N, -1), np.full(N, -1), np.full(N, -1)
    rows = np.arange(N)
    for t in range(T):
        alive = t_fail < 0
        run = np.where(np.abs(state[:, 2]) < S.CARTPOLE_ARM_ANGLE, run + 1, 0)
        newly = (t_arm < 0) & (run >= S.CARTPOLE_ARM_STEPS) & alive
        t_arm[newly] = t
        if fam.fault != "none":
            t_onset[newly] = t + delay[newly]
        active = (t_onset >= 0) & (t >= t_onset)
        since = np.where(active, t - t_onset, 0)
        if fam.fault == "push":  # the push acts on the plant at the onset step, before it is observed
            hit = (t_onset == t) & alive
            state[hit, 3] += param[hit]
        theta[:, t], thdot[:, t] = state[:, 2], state[:, 3]
        out = alive & ((np.abs(state[:, 0]) > S.CARTPOLE_X_LIMIT) | (np.abs(state[:, 2]) > S.CARTPOLE_THETA_LIMIT))
        counted = out & (t_arm >= 0) & (t >= np.where(t_onset >= 0, t_onset, t_arm))
        t_fail[out] = np.where(counted[out], t, T + t)  # T + t: terminated before the change (excluded)
        alive = t_fail < 0
        o = state + dist[:, t, 1:]
        seen[:, t] = o
        if fam.fault == "delay":
            o = np.where(active[:, None], seen[rows, np.clip(t - int(fam.value), 0, None)], o)
        if fam.fault == "bias_ramp":
            o[:, 2] += np.where(active, param * np.minimum(since / RAMP_STEPS, 1.0), 0.0)
        cmd = fast.step(o, prev).action
        a = cmd
        if fam.fault == "gain_ramp":
            a = cmd * np.where(active, 1.0 - (1.0 - fam.value) * np.minimum(since / RAMP_STEPS, 1.0), 1.0)[:, None]
        a = np.clip(a, -1.0, 1.0)
        obs[:, t], prev_a[:, t], act[:, t] = o, prev, a
        mp = np.where(active, fam.value, 0.1) if fam.fault == "masspole" else 0.1
        mc = np.where(active, fam.value, 1.0) if fam.fault == "masscart" else 1.0
        nxt = S.cartpole_step(state, a[:, 0] * 10.0 + dist[:, t, 0], masspole=mp, masscart=mc)
        state = np.where(alive[:, None], nxt, state)  # frozen after the termination
        prev = a
    return S.cartpole_episodes(f"harm_cartpole_{family}", seeds, obs, prev_a, act, theta, thdot, t_arm, t_onset,
                               t_fail, param)


def write_nominal_recording(path, model, seeds) -> int:
    """Write nominal episodes as a salsa-calibrate npz (obs, executed action, episode per step, dt, model_id).

    Only the steps before a termination are written (the frozen state after it is not operation). Returns the
    number of steps written.
    """
    ep = simulate_family("nominal", model, seeds)
    T = ep.obs.shape[1]
    alive = np.arange(T)[None, :] < np.where(ep.t_fail >= 0, ep.t_fail, T)[:, None]
    episode = np.broadcast_to(np.arange(len(seeds))[:, None], alive.shape)[alive]
    np.savez(path, obs=ep.obs[alive], action=ep.action[alive], episode=episode, dt=np.float64(DT),
             model_id=np.array(model.model_id))
    return int(alive.sum())


def main(argv=None) -> int:
    """``python -m salsa_ros.tools.harm_scenarios_cartpole --episodes N --seed S --out rec.npz``."""
    import argparse
    from salsa_ros import load_model
    ap = argparse.ArgumentParser(description="nominal CartPole episodes of this protocol as a salsa-calibrate npz")
    ap.add_argument("--model", default="salsa_ros/models/cartpole_h3.npz")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7_400_000, help="first reset seed (disjoint from the benchmark's)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    n = write_nominal_recording(a.out, load_model(a.model), a.seed + np.arange(a.episodes))
    print(f"wrote {n} steps ({n * DT / 3600:.2f} h) of {a.episodes} nominal episodes to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
