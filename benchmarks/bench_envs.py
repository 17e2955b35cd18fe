"""The reinforcement-learning environments' speed (ringsumo.envs), side by side in one run (the machine is noisy:
compare the ratios, quote two runs).

    python benchmarks/bench_envs.py [--scenario sumo-twin] [--steps 2000] [--repeat 3]

1. the vector environment (make_vec) for N = 1, 64, 1024 rings: environment steps a second (N steps of a ring
   each vector step) under a proportional headway policy (its own time left out), observations and rewards
   included, resets not (the warm-up of a reset is 25,000 human-only steps: its cost is printed apart);
2. a single RingEnv.step, and the compiled step under it (the environment's own call of envs._kernels.env_step);
3. the same RingEnv with backend="sumo" (libsumo);
4. a plain Python loop over the same ring (the humans' IDM and the commanded AV in Python floats, forward
   Euler: the usual hand-written environment), the reference.

5. resets: RingEnv.reset the first time, over --resets seeds the first time, and over the same seeds again (from
   the warm-up bank's cached end states: ringsumo.envs._rings.episode_start); backend="sumo" the first time
   and again (SUMO from its saved state);
6. the vector environment under uniformly random actions with its autoresets counted (--random-n rings,
   episodes of --random-horizon steps, --random-steps vector steps; serial): what an RL library sees;
7. the `paper` scenario's 1024 rings stepped laid out for SIMD (ringsumo.soa, what make_vec runs for them)
   against one ring after the other (RingBatch(simd=False)), serial and on the cores, side by side.

Best of --repeat; everything is compiled (or loaded from the cache) and reset before it is timed (sections 5
and 6 time the resets on purpose). ``--only resets`` runs sections 5 and 6 alone; they use only the API the
environments had before the warm-up bank, so that benchmarks/compare.py can run them against the old code.
"""

import argparse
import math
import time
import timeit

import numpy as np

from ringsumo.envs import RingEnv, make_vec
from ringsumo.envs._rings import EnvConfig, RingBatch
from ringsumo.ring import Horizon, RingSystem, initial_state
from ringsumo.scenario import load_scenario


def headway_policy(obs, v_scale, gap_scale):
    """A plain proportional policy on the local observations (own speed, gap, leader speed): the AVs keep driving
    and nothing collides, so no episode ends while timed (an AV held at one acceleration stops or runs into its
    leader within a few hundred steps)."""
    o = obs.reshape(obs.shape[:-1] + (-1, 3))
    v, g, vl = o[..., 0] * v_scale, o[..., 1] * gap_scale, o[..., 2] * v_scale
    return np.clip(0.3 * (g - 1.5 * v - 4.0) + 0.8 * (vl - v), -7.0, 3.0).astype(np.float32)


def time_steps(env, obs, steps, repeat):
    """Best over ``repeat`` runs of the seconds ``steps`` calls of env.step take (the policy's time left out)."""
    cfg = env.config
    runs = []
    for _ in range(repeat):
        spent = 0.0
        for _ in range(steps):
            u = headway_policy(obs, cfg.v_scale, cfg.gap_scale)
            t0 = time.perf_counter()
            obs, _, term, trunc, _ = env.step(u)
            spent += time.perf_counter() - t0
            if np.any(term) or np.any(trunc):
                raise RuntimeError("an episode ended while timed: the figure would include a reset")
        runs.append(spent)
    return min(runs), obs


def best(f, repeat):
    f()
    return min(timeit.repeat(f, number=1, repeat=repeat))


def python_ring_steps(x, v, L, length, human, av, u, dt, steps):
    """``steps`` steps of a ring in plain Python: IDM humans (paper form), AV ``av`` on the command u [m/s^2]."""
    v0, T, s0, a, b, delta = human
    sab = 2.0 * math.sqrt(a * b)
    n = len(x)
    x, v = list(x), list(v)
    acc = [0.0] * n
    for _ in range(steps):
        for i in range(n):
            j = i - 1 if i > 0 else n - 1
            g = x[j] - x[i] - length + (L if i == 0 else 0.0)
            s = s0 + v[i] * T + v[i] * (v[i] - v[j]) / sab
            acc[i] = a * (1.0 - (v[i] / v0) ** delta - (s / g) ** 2)
        acc[av] = u
        for i in range(n):
            x[i] += dt * v[i]
            v[i] = max(v[i] + dt * acc[i], 0.0)
        if x[n - 1] >= L:
            x = [xi - L for xi in x]
    return x, v


def reset_figures(sc, resets):
    """RingEnv.reset: the first call, seeds 0 .. resets - 1 the first time, the same seeds again [ms]."""
    env = RingEnv(sc)
    t0 = time.perf_counter()
    env.reset(seed=10**6)
    first = time.perf_counter() - t0
    passes = []
    for _ in range(2):
        spent = []
        for s in range(resets):
            t0 = time.perf_counter()
            env.reset(seed=s)
            spent.append(time.perf_counter() - t0)
        passes.append(1e3 * np.array(spent))
    print(f"\nRingEnv.reset ({sc.warmup_steps}-step warm-up)")
    print(f"  the first reset                                  {1e3 * first:9.3f} ms")
    for label, ms in zip(("the first time", "again"), passes, strict=True):
        print(
            f"  seeds 0..{resets - 1} {label + ':':<16} median {np.median(ms):9.3f} ms, max {ms.max():9.3f} ms, "
            f"mean {ms.mean():9.3f} ms"
        )
    if sc.flavour == "forward-euler":
        return
    sumo = RingEnv(sc, backend="sumo")  # the same seed twice: the same warm-up (driven, then loaded if saved)
    spent = []
    for _ in range(3):
        t0 = time.perf_counter()
        sumo.reset(seed=0)
        spent.append(time.perf_counter() - t0)
    sumo.close()
    print(f"  backend='sumo', seed 0 the first time          {1e3 * spent[0]:9.1f} ms")
    print(f"  backend='sumo', seed 0 again (best of 2)       {1e3 * min(spent[1:]):9.1f} ms")


def fill_bank(sc):
    """Every warm-up of the bank computed (and timed, once a process), so that the rate below is the steady one:
    a new warm-up seed drawn while timed would run its warm-up there. (Code from before the bank has none.)"""
    try:
        from ringsumo.envs._rings import WARMUP_SEEDS, episode_start, warmup_scenario
    except ImportError:
        return
    t0 = time.perf_counter()
    for w in range(WARMUP_SEEDS):
        episode_start(warmup_scenario(sc, w))
    if not getattr(fill_bank, "done", False):
        took = time.perf_counter() - t0
        print(f"  the rest of the bank of {WARMUP_SEEDS} warm-ups (those not drawn above) computed: {took:.2f} s")
        fill_bank.done = True


def random_action_rate(sc, N, horizon, steps, parallel=False):
    """Env steps a second of make_vec(N) under uniformly random actions, autoresets included; its rings one
    after another (serial) or shared among the cores (parallel)."""
    sc = sc.replace(horizon_steps=horizon)
    fill_bank(sc)
    vec = make_vec(sc, num_envs=N, parallel=parallel)
    vec.reset(seed=0)
    space = vec.single_action_space
    rng = np.random.default_rng(0)
    actions = rng.uniform(space.low, space.high, (steps + 20, N, space.shape[0])).astype(np.float32)
    for u in actions[:20]:  # the step compiled (or loaded) before timing
        vec.step(u)
    ended = 0
    t0 = time.perf_counter()
    for u in actions[20:]:
        _, _, term, trunc, _ = vec.step(u)
        ended += int(np.count_nonzero(term | trunc))
    t = time.perf_counter() - t0
    return steps * N / t, ended


def simd_figures(repeat, N=1024, steps=100):
    """Section 7: us a ring step of the paper's N rings, laid out for SIMD or one by one, serial and parallel."""
    cfg = EnvConfig.make("paper")
    u = np.zeros((N, cfg.n_avs))
    runs = {}
    for parallel in (False, True):
        for simd in (True, False):
            b = RingBatch(cfg, N, parallel=parallel, simd=simd)
            rng = np.random.default_rng(0)
            b.start_many(np.arange(N), [rng] * N)
            b.step(u)  # (compiled or loaded)
            runs[parallel, simd] = b

    def run(b):
        for _ in range(steps):
            b.step(u)

    t = {key: best(lambda b=b: run(b), repeat) / (steps * N) for key, b in runs.items()}
    print(f"\nthe paper's {N} rings, zero commands (no episode ends), best of {repeat}")
    for parallel in (False, True):
        mode = "parallel" if parallel else "serial"
        simd, rings = t[parallel, True], t[parallel, False]
        print(
            f"  {mode:<8} laid out for SIMD {1e6 * simd:7.3f} us a ring step, one by one {1e6 * rings:7.3f} us"
            f"   ({rings / simd:.2f}x)   {1 / simd:14,.0f} env steps/s"
        )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="sumo-twin")
    ap.add_argument("--steps", type=int, default=2000, help="vector steps timed per run (fewer for N = 1024)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=["resets", "simd"], help="sections 5 and 6 only (resets; random actions), or 7")
    ap.add_argument("--resets", type=int, default=100, help="seeds of section 5")
    ap.add_argument("--random-n", default="64,256", help="ring counts of section 6, comma-separated")
    ap.add_argument("--random-horizon", type=int, default=200, help="episode length of section 6 [steps]")
    ap.add_argument("--random-steps", type=int, default=400, help="vector steps timed in section 6")
    a = ap.parse_args()
    if a.only == "simd":
        simd_figures(a.repeat)
        return
    base = load_scenario(a.scenario)
    reset_figures(base, a.resets)
    print(
        f"\nvector environment under random actions, autoresets included (episodes of {a.random_horizon} steps,"
        f" {a.random_steps} vector steps, {base.warmup_steps}-step warm-up; serial and parallel alternated, best"
        f" of {a.repeat})"
    )
    for N in (int(n) for n in a.random_n.split(",")):
        rates: dict[bool, list] = {False: [], True: []}
        for _ in range(a.repeat):
            for parallel in (False, True):
                rates[parallel].append(random_action_rate(base, N, a.random_horizon, a.random_steps, parallel))
        for parallel, runs in rates.items():
            rate, ended = max(runs)
            mode = "parallel" if parallel else "serial  "
            print(f"  random actions N = {N:<5} {mode} env steps/s {rate:14,.0f}   ({ended} episodes ended)")
        ratio = max(rates[True])[0] / max(rates[False])[0]
        print(f"  random actions N = {N:<5} parallel / serial {ratio:.2f}x")
    if a.only == "resets":
        return
    sc = base.replace(horizon_steps=10**6)  # no episode ends while timed
    print(f"\nscenario {sc.name}: {sc.n_vehicles} vehicles, flavour {sc.flavour}; best of {a.repeat}")

    # the reference for the machine's load: the core's own humans-only rollout of this ring, per ring step
    x0, v0 = initial_state(sc)
    humans = Horizon(RingSystem.from_scenario(sc), x0, v0, 5000)
    t_core = best(lambda: humans.rollout(record=False), a.repeat) / 5000
    batch = Horizon(RingSystem.from_scenario(sc), np.tile(x0, (1024, 1)), np.tile(v0, (1024, 1)), 50)
    t_core_1024 = best(lambda: batch.rollout(record=False), a.repeat) / (50 * 1024)
    print(
        f"reference: the core's humans-only rollout of this ring, {1e6 * t_core:.3f} us a ring step alone, "
        f"{1e6 * t_core_1024:.3f} us in a batch of 1024 (serial)"
    )

    rows = []
    for N in (1, 64, 1024):
        for parallel in (False, True) if N > 1 else (False,):
            vec = make_vec(sc, num_envs=N, parallel=parallel)
            t0 = time.perf_counter()
            obs, _ = vec.reset(seed=0)
            t_reset = time.perf_counter() - t0
            steps = max(50, a.steps // max(1, N // 64))
            _, obs = time_steps(vec, obs, 20, 1)  # compiled (or loaded) before timing
            t, _ = time_steps(vec, obs, steps, a.repeat)
            rows.append((N, "parallel" if parallel else "serial", steps * N / t, 1e6 * t / steps, t_reset / N))
    print("\nvector environment (make_vec): observations and rewards included, resets apart")
    print(
        f"{'N':>6} {'kernel':>9} {'env steps/s':>14} {'us / vector step':>17} {'us / ring step':>15}"
        f" {'reset s / ring':>15}"
    )
    for N, kind, sps, us, rs in rows:
        print(f"{N:>6} {kind:>9} {sps:>14,.0f} {us:>17.1f} {us / N:>15.3f} {rs:>15.4f}")
    best_1024 = min(r[3] for r in rows if r[0] == 1024) / 1024

    env = RingEnv(sc)
    obs, _ = env.reset(seed=0)
    n_single = 5000
    _, obs = time_steps(env, obs, 100, 1)
    t_env = time_steps(env, obs, n_single, a.repeat)[0] / n_single
    b = env._batch
    x, v, t, G = b.x.copy(), b.v.copy(), b.t.copy(), b.G.copy()
    u = np.zeros((1, b.k))

    def compiled():  # the environment's own call of its compiled step (its specialisation: no dispatcher)
        b.x[:], b.v[:], b.t[:], b.G[:] = x, v, t, G  # from one state each run: no collision, no horizon
        for _ in range(200):
            b.step(u)

    t_kernel = best(compiled, a.repeat * 5) / 200

    t_sumo = math.nan
    if sc.flavour != "forward-euler":
        sumo_env = RingEnv(sc.replace(horizon_steps=3000), backend="sumo")
        obs, _ = sumo_env.reset(seed=0)
        n_sumo = 500
        t_sumo = time_steps(sumo_env, obs, n_sumo, a.repeat)[0] / n_sumo
        sumo_env.close()

    h = sc.human
    human = (h.v0, h.T, h.s0, h.a, h.b, h.delta)
    x0, v0 = b.x[0].copy(), b.v[0].copy()
    n_py = 500
    t_py = (
        best(
            lambda: python_ring_steps(x0, v0, sc.length, sc.vehicle_length, human, int(b.av[0, 0]), 0.0, sc.dt, n_py),
            a.repeat,
        )
        / n_py
    )

    print("\none ring, one step")
    print(f"  RingEnv.step (internal)           {1e6 * t_env:9.2f} us")
    print(f"    of which the compiled step        {1e6 * t_kernel:9.2f} us")
    print(f"  RingEnv.step (backend='sumo')     {1e6 * t_sumo:9.2f} us   ({t_sumo / t_env:.0f} x the internal step)")
    print(f"  plain Python loop, same ring      {1e6 * t_py:9.2f} us   ({t_py / t_env:.0f} x the internal step)")
    print(
        f"  vector env at N = 1024 per ring   {best_1024:9.3f} us   "
        f"(the Python loop takes {t_py / (1e-6 * best_1024):.0f} x as long)"
    )
    simd_figures(a.repeat)


if __name__ == "__main__":
    main()
