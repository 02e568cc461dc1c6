#!/usr/bin/env python3
"""Fly a trained `wac` policy in RLSchool's own simulator (issue 10's independent check).

The policy's network, observation and action map are re-implemented here in numpy from the
project's documentation (docs/model.md §3.1 and §5, docs/method.md §2.2 and §8.2, the layout
table of src/observation.rs); nothing of `wac` is imported or called while flying. The
simulator is the PyPI package `rlschool` (1.0.3: `Quadrotor(task="hovering_control")`, numpy
only); its renderer is never imported.

    python rlschool_closed_loop.py CHECKPOINT [--episodes 50] [--seed 0] [--json OUT.json]
    python rlschool_closed_loop.py CHECKPOINT --check-obs [--wac BIN] [--obs-dump BIN]
    python rlschool_closed_loop.py CHECKPOINT --controller pid     # the nominal PID instead
    python rlschool_closed_loop.py CHECKPOINT --starts-from EVAL.mcap  # wac eval's starts
    python rlschool_closed_loop.py CHECKPOINT --check-kicks EVAL.mcap  # reset distributions

CHECKPOINT is a checkpoint folder (model.safetensors + config.toml), a `model.safetensors`
file, or a run folder (then, as `wac eval`: checkpoints/best, else checkpoints/latest).

Episode i starts from RLSchool's own random reset, drawn from numpy's global generator after
`np.random.seed([SEED, i])` (legacy MT19937 seeded by the pair), so one episode can be
flown again on its own. See docs/results/peer-rlschool/README.md for the set-up and results.
"""

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import tomllib

import numpy as np

# Never import RLSchool's renderer (pyglet, trimesh, a display): env.py tries
# `from rlschool.quadrotor.render import RenderWindow` inside try/except; a None entry in
# sys.modules makes that import fail at once, so env.NO_DISPLAY is set and nothing is loaded.
sys.modules["rlschool.quadrotor.render"] = None

OBS_NAMES = ["b_v_x", "b_v_y", "b_v_z", "b_x", "b_y", "b_z", "acc_x", "acc_y", "acc_z",
             "gyro_x", "gyro_y", "gyro_z", "pitch", "roll", "yaw", "z"]
LAYOUT_DIM = {"rlschool": 16, "integral": 19, "extended": 23}
HOLD_RADIUS = 0.5  # m, docs/method.md §8.2 (horizontal hold)


# ----------------------------------------------------------------------------------------
# The checkpoint: configuration and actor
# ----------------------------------------------------------------------------------------

def resolve_checkpoint(path):
    """(checkpoint folder, model file) behind PATH, as `wac eval` resolves a model."""
    if os.path.isfile(path):
        return os.path.dirname(os.path.abspath(path)), path
    if os.path.isfile(os.path.join(path, "model.safetensors")):
        return path, os.path.join(path, "model.safetensors")
    for slot in ("best", "latest"):
        d = os.path.join(path, "checkpoints", slot)
        if os.path.isfile(os.path.join(d, "model.safetensors")):
            return d, os.path.join(d, "model.safetensors")
    sys.exit(f"{path}: not a checkpoint folder, a model.safetensors, nor a run folder with "
             "checkpoints/best or checkpoints/latest")


def load_checkpoint(path):
    """The configuration (the TOML the weights file carries), the actor's arch and tensors."""
    from safetensors import safe_open
    from safetensors.numpy import load_file

    folder, model = resolve_checkpoint(path)
    with safe_open(model, "np") as f:
        meta = f.metadata() or {}
    tensors = load_file(model)
    if "config_toml" in meta:
        config = tomllib.loads(meta["config_toml"])
        side = os.path.join(folder, "config.toml")
        if os.path.isfile(side):
            with open(side, "rb") as fh:
                if tomllib.load(fh) != config:
                    print(f"warning: {side} differs from the configuration inside {model}; "
                          "using the one inside (what `wac eval` uses)")
    else:
        with open(os.path.join(folder, "config.toml"), "rb") as fh:
            config = tomllib.load(fh)
    if "actor.arch" not in meta:
        sys.exit(f"{model}: no `actor.arch` metadata entry: not a wac checkpoint")
    arch = json.loads(meta["actor.arch"])
    return folder, model, config, arch, tensors


class Actor:
    """The deterministic actor mu(s) (docs/method.md §2.2): layer l is y = f_l(W_l x + b_l),
    W_l stored [out, in], in float32 as `wac` computes it (`nn::Real`)."""

    def __init__(self, arch, tensors, prefix="actor"):
        if arch.get("kind") != "mlp":
            sys.exit(f"actor kind {arch.get('kind')!r}: only an MLP actor is supported")
        sizes, acts = arch["sizes"], arch["activations"]
        if len(acts) != len(sizes) - 1:
            sys.exit(f"actor arch: {len(sizes)} sizes but {len(acts)} activations")
        if acts[-1] not in ("tanh", "tanh_fast"):
            sys.exit(f"actor output activation {acts[-1]!r}: a tanh output in [-1, 1] expected")
        self.layers = []
        for l, act in enumerate(acts):
            w = tensors[f"{prefix}.layers.{l}.weight"].astype(np.float32)
            b = tensors[f"{prefix}.layers.{l}.bias"].astype(np.float32)
            if w.shape != (sizes[l + 1], sizes[l]) or b.shape != (sizes[l + 1],):
                sys.exit(f"actor layer {l}: weight {w.shape}, bias {b.shape}; arch says "
                         f"{sizes[l + 1]}x{sizes[l]}")
            if act not in ("tanh", "tanh_fast", "relu", "identity"):
                sys.exit(f"actor layer {l}: activation {act!r} is not supported")
            self.layers.append((w, b, act))
        self.input_dim, self.output_dim = sizes[0], sizes[-1]
        # `tanh_fast` is wac's rational approximation (relative error <= 3.6e-7,
        # docs/method.md §2.2); np.tanh stands in for it here.
        self.approx = any(a == "tanh_fast" for a in acts)

    def __call__(self, x):
        y = np.asarray(x, dtype=np.float64).astype(np.float32)
        for w, b, act in self.layers:
            y = w @ y + b
            if act in ("tanh", "tanh_fast"):
                y = np.tanh(y)
            elif act == "relu":
                y = np.maximum(y, np.float32(0.0))
        return y.astype(np.float64)


# ----------------------------------------------------------------------------------------
# Observation and action map
# ----------------------------------------------------------------------------------------

def heading_matrix(pitch, roll):
    """M = Ry(pitch) Rx(roll): body frame to the heading frame (yaw dropped), as the PID's
    horizontal loop (docs/method.md §5.1 step 1)."""
    ct, st = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return ry @ rx


class ObsBuilder:
    """The network observation of `[observation]` (src/observation.rs's layout table):

    * `rlschool`: the 16 sensor values (docs/model.md §5);
    * `integral`: + I_z, I_x, I_y, the PID's integrators: I_z += (target_height - z) dt,
      (I_x, I_y) += -(M b_p)_{x,y} dt with M = Ry(pitch) Rx(roll), each clamped to
      +-integral_max, updated with the current observation before the policy acts;
    * `extended`: + the previous executed normalised action (zero at an episode start).
    """

    def __init__(self, config):
        obs = config.get("observation", {})
        self.layout = obs.get("layout", "rlschool")
        if self.layout not in LAYOUT_DIM:
            sys.exit(f"observation.layout = {self.layout!r}: this check supports "
                     f"{', '.join(LAYOUT_DIM)} only")
        self.dim = LAYOUT_DIM[self.layout]
        self.dt = float(config["airframe"]["control_dt"])
        self.target = float(config["task"]["target_height"])
        self.imax = float(obs.get("integral_max", 2.0))
        self.reset()

    def reset(self):
        self.integ = np.zeros(3)
        self.prev = np.zeros(4)

    def build(self, o):
        o = np.asarray(o, dtype=np.float64)
        if self.layout == "rlschool":
            return o.copy()
        h = heading_matrix(o[12], o[13]) @ o[3:6]
        err = np.array([self.target - o[15], -h[0], -h[1]])
        self.integ = np.clip(self.integ + err * self.dt, -self.imax, self.imax)
        parts = [o, self.integ]
        if self.layout == "extended":
            parts.append(self.prev)
        return np.concatenate(parts)

    def executed(self, a):
        self.prev = np.asarray(a, dtype=np.float64).copy()


def hover_voltage(af):
    """U_h = phi w_h + M_m R_A / phi, w_h = sqrt(m g / (4 C_T0)) (docs/model.md §10)."""
    w_h = math.sqrt(af["mass"] * af["gravity"] / (4.0 * af["thrust_coeffs"][0]))
    return af["motor_constant"] * w_h + \
        af["motor_load_torque"] * af["armature_resistance"] / af["motor_constant"]


class ActionMap:
    """Normalised action a in [-1, 1] to volts (docs/model.md §3.1), clipped to
    [U_min, U_max]: `parl` U = U_min + (a + 1)(U_max - U_min)/2; `hover`
    U = U_h + s a (+ (S - s) a^3 with the cubic tail S = action_span_max > s)."""

    def __init__(self, config):
        af, task = config["airframe"], config["task"]
        if af.get("motor_model", "rlschool") != "rlschool":
            sys.exit("airframe.motor_model is not `rlschool`: RLSchool flies volts only")
        self.kind = task.get("action_map", "parl")
        self.lo, self.hi = float(af["voltage_min"]), float(af["voltage_max"])
        self.u_h = hover_voltage(af)
        half = 0.5 * (self.hi - self.lo)
        span = float(task.get("action_span", 0.0))
        span_max = float(task.get("action_span_max", 0.0))
        self.s = span if (self.kind == "hover" and span > 0.0) else half
        self.c = max(span_max - span, 0.0) if (self.kind == "hover" and span > 0.0) else 0.0
        if self.kind not in ("parl", "hover"):
            sys.exit(f"task.action_map = {self.kind!r} is not supported")

    def volts(self, a):
        a = np.asarray(a, dtype=np.float64)
        if self.kind == "parl":
            u = self.lo + (a + 1.0) * self.s
        else:
            u = self.u_h + self.s * a + self.c * a ** 3
        return np.clip(u, self.lo, self.hi)


class Pid:
    """The nominal cascaded hover PID of docs/method.md §5.1 (a sanity baseline: the same
    controller `wac eval --pid` flies), written from that section."""

    def __init__(self, config):
        p, af = config["pid"], config["airframe"]
        self.g = p
        self.dt = float(af["control_dt"])
        self.target = float(config["task"]["target_height"])
        self.u_h = hover_voltage(af)
        self.lo, self.hi = float(af["voltage_min"]), float(af["voltage_max"])
        self.reset()

    def reset(self):
        self.iz, self.i1, self.i2 = 0.0, 0.0, 0.0

    def act(self, o):
        g = self.g
        pitch, roll, yaw = o[12], o[13], o[14]
        m = heading_matrix(pitch, roll)
        cy, sy = math.cos(yaw), math.sin(yaw)
        rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        v_world = rz @ m @ o[0:3]
        v_head, p_head = m @ o[0:3], m @ o[3:6]
        im = g["integral_max"]
        e_z = self.target - o[15]
        self.iz = min(max(self.iz + e_z * self.dt, -im), im)
        u_z = g["kp_z"] * e_z + g["ki_z"] * self.iz - g["kd_z"] * v_world[2]
        e1, e2 = -p_head[0], -p_head[1]
        self.i1 = min(max(self.i1 + e1 * self.dt, -im), im)
        self.i2 = min(max(self.i2 + e2 * self.dt, -im), im)
        tm = g["tilt_max"]
        th_d = min(max(g["kp_xy"] * e1 + g["ki_xy"] * self.i1 - g["kd_xy"] * v_head[0], -tm), tm)
        ph_d = -min(max(g["kp_xy"] * e2 + g["ki_xy"] * self.i2 - g["kd_xy"] * v_head[1], -tm), tm)
        u_ph = -g["kp_att"] * (roll - ph_d) - g["kd_att"] * o[9]
        u_th = -g["kp_att"] * (pitch - th_d) - g["kd_att"] * o[10]
        if g.get("kd_yaw", 0.0) != 0.0:
            sys.exit("pid.kd_yaw > 0 is not implemented in this check")
        ff = self.u_h / math.sqrt(max(math.cos(roll) * math.cos(pitch), g["tilt_comp_floor"]))
        s_ph = np.array([1.0, 1.0, -1.0, -1.0])
        s_th = np.array([-1.0, 1.0, 1.0, -1.0])
        return np.clip(ff + u_z + s_ph * u_ph + s_th * u_th, self.lo, self.hi)


class ActorPolicy:
    def __init__(self, actor, builder, amap):
        self.actor, self.builder, self.amap = actor, builder, amap
        self.last_input, self.last_action = None, None

    def reset(self):
        self.builder.reset()

    def act(self, o):
        x = self.builder.build(o)
        a = self.actor(x)
        self.builder.executed(a)
        self.last_input, self.last_action = x, a
        return self.amap.volts(a)


class PidPolicy:
    def __init__(self, pid):
        self.pid = pid
        self.last_input, self.last_action = None, None

    def reset(self):
        self.pid.reset()

    def act(self, o):
        # The PID's volts are flown as they are (as `wac eval --pid`); the action map is
        # not involved.
        u = self.pid.act(np.asarray(o, dtype=np.float64))
        self.last_input, self.last_action = np.asarray(o, dtype=np.float64), None
        return u


# ----------------------------------------------------------------------------------------
# RLSchool
# ----------------------------------------------------------------------------------------

def make_env(nt):
    import contextlib
    import io
    import warnings
    # gym 0.26 prints a notice about its maintenance to stderr on import: keep it out.
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        import rlschool
        from rlschool.quadrotor import env as rls_env
        from rlschool.quadrotor import quadrotorsim
    if not rls_env.NO_DISPLAY:
        sys.exit("RLSchool's renderer was imported; refusing (it must not be)")
    env = rls_env.Quadrotor(task="hovering_control", nt=nt)
    return env, rls_env, quadrotorsim, getattr(rlschool, "__version__", None)


def rlschool_version():
    try:
        from importlib.metadata import version
        return version("rlschool")
    except Exception:
        return "unknown"


def check_config_against_rlschool(config, env, quadrotorsim):
    """The checkpoint's [airframe]/[task] against RLSchool's parsed config.json and env."""
    af, task = config["airframe"], config["task"]
    s = env.simulator
    cfg = s.cfg
    checks = [
        ("airframe.mass", af["mass"], s._quality),
        ("airframe.gravity", af["gravity"], quadrotorsim.GRAVITY_ACCELERATION),
        ("airframe.inertia", af["inertia"], [s._inertia[i, i] for i in range(3)]),
        ("airframe.drag_force", af["drag_force"], [s._drag_coeff_force[i, i] for i in range(3)]),
        ("airframe.drag_torque", af["drag_torque"],
         [s._drag_coeff_momentum[i, i] for i in range(3)]),
        ("airframe.cog_offset", af["cog_offset"], list(s._gravity_center)),
        ("airframe.thrust_coeffs", af["thrust_coeffs"],
         [s._thrust_coeff_ct_0, s._thrust_coeff_ct_1, s._thrust_coeff_ct_2]),
        ("airframe.motor_load_torque", af["motor_load_torque"], s._thrust_coeff_mm),
        ("airframe.rotor_inertia", af["rotor_inertia"], s._thrust_coeff_jm),
        ("airframe.armature_resistance", af["armature_resistance"], s._thrust_coeff_ra),
        ("airframe.motor_constant", af["motor_constant"], s._thrust_coeff_phi),
        ("airframe.rotor_positions", af["rotor_positions"], s._propeller_coord.tolist()),
        ("airframe.voltage_min", af["voltage_min"], s._min_voltage),
        ("airframe.voltage_max", af["voltage_max"], s._max_voltage),
        ("airframe.substep", af["substep"], s._precision),
        ("airframe.control_dt", af["control_dt"], env.dt),
        ("airframe.limit_position", af["limit_position"], s._fail_max_range),
        ("airframe.limit_speed", af["limit_speed"], s._fail_max_velocity),
        ("airframe.limit_rate", af["limit_rate"], s._fail_max_angular_velocity),
        ("task.episode_steps", task["episode_steps"], env.nt),
        ("task.start_height", task["start_height"], env.z_offset),
        ("task.target_height (RLSchool: the start point)", task["target_height"], env.z_offset),
        ("task.reset_velocity", task["reset_velocity"], float(cfg["init_velocity"]["noisy"])),
        ("task.reset_rate", task["reset_rate"], float(cfg["init_angular_velocity"]["noisy"])),
        ("task.healthy_reward", task["healthy_reward"], env.healthy_reward),
    ]
    bad = []
    for name, ours, theirs in checks:
        a, b = np.asarray(ours, dtype=np.float64), np.asarray(theirs, dtype=np.float64)
        # RLSchool stores several constants as float32: compare to float32 precision.
        if a.shape != b.shape or not np.allclose(a, b, rtol=1e-6, atol=1e-9):
            bad.append(f"  {name}: checkpoint {ours}, RLSchool {theirs}")
    if af.get("yaw_signs") != [-1.0, 1.0, -1.0, 1.0]:
        bad.append(f"  airframe.yaw_signs: {af.get('yaw_signs')}, RLSchool -1, +1, -1, +1")
    if af.get("motor_model", "rlschool") != "rlschool":
        bad.append("  airframe.motor_model is not rlschool")
    return bad


def fly_episode(env, policy, seed, episode, nt, record=False, start=None):
    """One episode from RLSchool's random reset, or from START = (v0, w0) (world velocity,
    body rates) set after the reset. Sample 0 is the reset state, sample k the state after
    step k (docs/method.md §8.2's convention)."""
    np.random.seed([seed, episode])
    if env.ct != 0:
        raise RuntimeError("RLSchool's step counter is not zero at a reset")
    obs = env.reset()
    sim = env.simulator
    if start is not None:
        # float64 arrays, as RLSchool's own reset leaves them; the reset observation is
        # rebuilt by RLSchool's own functions.
        sim.global_velocity = np.array(start[0], dtype=np.float64)
        sim.body_angular_velocity = np.array(start[1], dtype=np.float64)
        env._update_state(sim.get_sensor(), sim.get_state())
        obs = env._convert_state_to_ndarray()
    v0 = np.array(sim.global_velocity, dtype=np.float64)
    w0 = np.array(sim.body_angular_velocity, dtype=np.float64)
    policy.reset()
    pos = [np.array(sim.global_position, dtype=np.float64)]
    height = [float(obs[15])]
    rewards, crashed, fault = [], False, None
    rec = {"obs": [np.asarray(obs, dtype=np.float64)], "input": [], "action": [], "volts": []}
    for k in range(1, nt + 1):
        u = policy.act(obs)
        if record:
            rec["input"].append(policy.last_input)
            rec["action"].append(policy.last_action)
            rec["volts"].append(np.array(u))
        try:
            obs, r, done, _info = env.step(u)
        except Exception as e:  # RLSchool's hard limits raise (docs/model.md §4.5)
            crashed, fault = True, str(e)
            env.ct = 0
            break
        rewards.append(float(r))
        pos.append(np.array(sim.global_position, dtype=np.float64))
        height.append(float(obs[15]))
        if record:
            rec["obs"].append(np.asarray(obs, dtype=np.float64))
        if done:
            # RLSchool folds crash and time limit into one `done` (and zeroes env.ct): a
            # crash is a `done` before the limit, or a height below the floor at the limit.
            crashed = k < nt or height[-1] < 0.0
            break
    return {
        "episode": episode, "v0": v0, "w0": w0, "pos": np.array(pos),
        "height": np.array(height), "rewards": np.array(rewards), "crashed": crashed,
        "fault": fault, "steps": len(rewards), "record": rec if record else None,
    }


# ----------------------------------------------------------------------------------------
# Metrics (docs/method.md §8.2)
# ----------------------------------------------------------------------------------------

def metrics(eps, nt, settle, target, band, success_fraction):
    """`wac eval`'s metrics: the steady window is steps settle+1 ... nt; statistics pool every
    step of every episode in the window (a crashed episode contributes the steps it flew);
    time in band and horizontal hold count the steps a crash cut off as outside."""
    dev, inband, hold, planned = [], 0, 0, 0
    per = []
    for e in eps:
        w = slice(settle + 1, nt + 1)
        p, h = e["pos"][w], e["height"][w]
        d = np.column_stack([p[:, 0], p[:, 1], h - target]) if len(p) else np.zeros((0, 3))
        dev.append(d)
        ib = int(np.sum(np.abs(h - target) < band))
        hd = int(np.sum(np.hypot(p[:, 0], p[:, 1]) < HOLD_RADIUS)) if len(p) else 0
        n = nt - settle
        inband, hold, planned = inband + ib, hold + hd, planned + n
        full = np.column_stack([e["pos"][1:, 0], e["pos"][1:, 1], e["height"][1:] - target])
        per.append({
            "episode": e["episode"], "steps": e["steps"], "crashed": e["crashed"],
            "return": float(e["rewards"].sum()),
            "mean_abs": np.abs(d).mean(axis=0).tolist() if len(d) else [math.nan] * 3,
            "max_abs": np.abs(d).max(axis=0).tolist() if len(d) else [math.nan] * 3,
            "max_abs_all": np.abs(full).max(axis=0).tolist() if len(full) else [math.nan] * 3,
            "time_in_band": ib / n, "horizontal_hold": hd / n,
            "success": (not e["crashed"]) and ib / n >= success_fraction,
            "final_drift": float(np.hypot(*e["pos"][-1, :2])),
            "v0": e["v0"].tolist(), "w0": e["w0"].tolist(), "fault": e["fault"],
        })
    d = np.concatenate(dev) if dev else np.zeros((0, 3))
    full = np.concatenate([np.column_stack([e["pos"][1:, 0], e["pos"][1:, 1],
                                            e["height"][1:] - target]) for e in eps])
    crashes = sum(e["crashed"] for e in eps)
    rets = np.array([x["return"] for x in per])
    tib = inband / planned
    return {
        "episodes": len(eps), "crashes": crashes,
        "mean_return": float(rets.mean()), "std_return": float(rets.std()),
        "mean_length": float(np.mean([e["steps"] for e in eps])),
        "time_in_band": tib, "horizontal_hold": hold / planned,
        "hover_success": crashes == 0 and tib >= success_fraction,
        "successful_episodes": sum(x["success"] for x in per),
        "steady": {
            "samples": len(d),
            "mean_abs": np.abs(d).mean(axis=0).tolist(),
            "rms": np.sqrt((d ** 2).mean(axis=0)).tolist(),
            "max_abs": np.abs(d).max(axis=0).tolist(),
            "mean_horizontal_distance": float(np.hypot(d[:, 0], d[:, 1]).mean()),
        },
        "max_abs_all_steps": np.abs(full).max(axis=0).tolist(),
        "final_drift_mean": float(np.mean([x["final_drift"] for x in per])),
        "final_drift_max": float(np.max([x["final_drift"] for x in per])),
        "per_episode": per,
    }


def print_metrics(m, label):
    s = m["steady"]
    f = lambda v: " / ".join(f"{x:.4f}" for x in v)  # noqa: E731
    print(f"\n{label}")
    print(f"  crashes                          {m['crashes']}/{m['episodes']}")
    print(f"  hover success (>= 95% in band)   {'yes' if m['hover_success'] else 'no'} "
          f"({m['successful_episodes']}/{m['episodes']} eps)")
    print(f"  return, mean +- std              {m['mean_return']:.0f} +- {m['std_return']:.0f}")
    print(f"  episode length (steps)           {m['mean_length']:.1f}")
    print(f"  time in +-0.5 m band (201-1000)  {100 * m['time_in_band']:.1f}%")
    print(f"  horizontal hold, 0.5 m (201-1000) {100 * m['horizontal_hold']:.1f}%")
    print(f"  mean |dev| x / y / z (m)         {f(s['mean_abs'])}")
    print(f"  rms dev x / y / z (m)            {f(s['rms'])}")
    print(f"  max |dev| x / y / z (m)          {f(s['max_abs'])}")
    print(f"  max |dev|, all steps (m)         {f(m['max_abs_all_steps'])}")
    print(f"  horizontal distance, mean (m)    {s['mean_horizontal_distance']:.4f}")
    print(f"  final drift, mean / max (m)      {m['final_drift_mean']:.4f} / "
          f"{m['final_drift_max']:.4f}")


# ----------------------------------------------------------------------------------------
# --check-obs
# ----------------------------------------------------------------------------------------

def write_rows(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        if header:
            w.writerow(header)
        for r in rows:
            w.writerow([repr(float(x)) for x in r])


def read_csv(path):
    with open(path) as fh:
        r = csv.reader(fh)
        header = next(r)
        rows = [[float(x) for x in row] for row in r]
    return header, np.array(rows)


def wac_sim(wac, config_path, volts, v0, w0, tmp):
    """Replay volts in `wac sim` from the start state (v0, w0): its 16 observation columns,
    row k the observation after step k (row 0 the reset one)."""
    act = os.path.join(tmp, "volts.csv")
    write_rows(act, ["u0", "u1", "u2", "u3"], volts)
    out = os.path.join(tmp, "sim.csv")
    cmd = [wac, "sim", "--config", config_path, "--actions", act,
           "--init-velocity", ",".join(repr(float(x)) for x in v0),
           "--init-rates", ",".join(repr(float(x)) for x in w0), "--out", out]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    header, rows = read_csv(out)
    return rows[:, [header.index(n) for n in OBS_NAMES]]


def fixture_check(env, wac, config_path, fixture_dir, tmp):
    """Drive RLSchool (this install) with each recorded fixture's start state and actions:
    its observations against the recording, and against `wac sim` replaying the same."""
    print(f"\n[1] fixtures {fixture_dir}: live RLSchool vs the recording, and vs `wac sim`")
    files = sorted(f for f in os.listdir(fixture_dir) if f.endswith(".json"))
    for name in files:
        with open(os.path.join(fixture_dir, name)) as fh:
            fx = json.load(fh)
        # The recordings overwrote the start state after reset(); RLSchool's own reset leaves
        # v and omega float64 (float32 zeros plus a float64 kick), an overwrite may leave them
        # float32. Both are tried; the closer one is reported (the other moves the
        # observation by ~1e-6, float32 rounding of the state).
        best = None
        for dtype in (np.float32, np.float64):
            env.reset()
            env.simulator.global_velocity = np.array(fx["init_velocity_world"], dtype=dtype)
            env.simulator.body_angular_velocity = np.array(fx["init_angular_velocity_body"],
                                                           dtype=dtype)
            run = []
            for u in fx["actions"]:
                o, _r, done, _ = env.step(np.array(u))
                run.append(np.asarray(o, dtype=np.float64))
                if done:
                    break
            env.ct = 0
            run = np.array(run)
            d = np.abs(run - np.array(fx["obs"])[: len(run)]).max()
            if best is None or d < best[0]:
                best = (d, run, np.dtype(dtype).name)
        d_rec, live, dtype_name = best
        line = (f"  {name:22s} {len(live):4d} steps: |live - recorded| max {d_rec:.2e} "
                f"(start {dtype_name})")
        if wac:
            sim = wac_sim(wac, config_path, np.array(fx["actions"])[: len(live)],
                          fx["init_velocity_world"], fx["init_angular_velocity_body"], tmp)
            n = min(len(sim) - 1, len(live))
            d = np.abs(sim[1:n + 1] - live[:n])
            first = d[:100].max()
            line += f"; |wac sim - RLSchool| max {first:.2e} (first 100), {d.max():.2e} (all {n})"
        print(line)


def dump_check(dump, folder, eps, tmp):
    """Feed the sensor observations RLSchool gave this script's policy to `wac`'s own
    ActorPolicy (tests/peers/wac_obs_dump): the network input, the action and the volts that
    `wac eval` would compute from the same sensor stream, against this script's."""
    worst = {"sensor": 0.0, "integrals": 0.0, "prev_action": 0.0, "action": 0.0, "volts": 0.0}
    steps = 0
    for e in eps:
        rec = e["record"]
        n = len(rec["input"])
        obs_path = os.path.join(tmp, f"obs{e['episode']}.csv")
        write_rows(obs_path, OBS_NAMES, rec["obs"][:n])
        out = subprocess.run([dump, folder, obs_path], check=True, capture_output=True,
                             text=True).stdout
        lines = out.strip().splitlines()
        header = lines[0].split(",")
        rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
        dim = len(rec["input"][0])
        theirs_in = rows[:, 1:1 + dim]
        theirs_a = rows[:, 1 + dim:5 + dim]
        theirs_u = rows[:, 5 + dim:9 + dim]
        if header[1:1 + dim][:16] != OBS_NAMES:
            raise RuntimeError(f"wac-obs-dump's columns {header[1:17]} are not the 16 names")
        ours_in = np.array(rec["input"])
        worst["sensor"] = max(worst["sensor"], np.abs(ours_in[:, :16] - theirs_in[:, :16]).max())
        if dim > 16:
            worst["integrals"] = max(worst["integrals"],
                                     np.abs(ours_in[:, 16:19] - theirs_in[:, 16:19]).max())
        if dim > 19:
            worst["prev_action"] = max(worst["prev_action"],
                                       np.abs(ours_in[:, 19:23] - theirs_in[:, 19:23]).max())
        worst["action"] = max(worst["action"], np.abs(np.array(rec["action"]) - theirs_a).max())
        worst["volts"] = max(worst["volts"], np.abs(np.array(rec["volts"]) - theirs_u).max())
        steps += n
    return worst, steps, header[1:1 + dim]


def check_obs(args, env, config, folder, model, policy, nt):
    wac = args.wac if args.wac and shutil_which(args.wac) else None
    config_path = os.path.join(folder, "config.toml")
    with tempfile.TemporaryDirectory(prefix="peer-rls-") as tmp:
        if not os.path.isfile(config_path):
            config_path = os.path.join(tmp, "config.toml")
            from safetensors import safe_open
            with safe_open(model, "np") as f, open(config_path, "w") as out:
                out.write(f.metadata()["config_toml"])
        if not wac:
            print(f"note: `{args.wac}` not found: the `wac sim` comparisons are skipped")
        if os.path.isdir(args.fixtures):
            fixture_check(env, wac, config_path, args.fixtures, tmp)
        else:
            print(f"note: no fixture folder {args.fixtures}: [1] skipped")

        n_ep = args.check_episodes
        print(f"\n[2] {n_ep} closed-loop episodes flown by this script in RLSchool (seed "
              f"{args.seed}): every step's network input, action and volts against wac's "
              "ActorPolicy fed the same sensor observations")
        eps = [fly_episode(env, policy, args.seed, i, nt, record=True) for i in range(n_ep)]
        dump = args.obs_dump if args.obs_dump and os.path.isfile(args.obs_dump) else None
        if isinstance(policy, PidPolicy):
            print("  (the PID flies: there is no actor input to compare)")
        elif dump:
            worst, steps, names = dump_check(dump, folder, eps, tmp)
            print(f"  wac-obs-dump columns: {', '.join(names)}")
            print(f"  {steps} steps compared; largest |this script - wac|:")
            for k, v in worst.items():
                print(f"    {k:12s} {v:.3e}")
        else:
            print(f"  note: no wac-obs-dump binary at {args.obs_dump!r}: build it with "
                  "`cargo build --release --manifest-path tests/peers/wac_obs_dump/Cargo.toml "
                  "--target-dir target/peer-obs-dump`; [2] skipped")

        if wac:
            pid_check(env, wac, config_path, config, args.seed, n_ep, nt, tmp)
            print("\n[4] the same episodes' volts replayed open loop in `wac sim` from "
                  "RLSchool's start state: wac's 16 sensor values against RLSchool's")
            for e in eps:
                rec = e["record"]
                sim = wac_sim(wac, config_path, np.array(rec["volts"]), e["v0"], e["w0"], tmp)
                live = np.array(rec["obs"])
                n = min(len(sim), len(live))
                d = np.abs(sim[:n] - live[:n])
                cols = [f"{d[:k].max():.2e}" for k in (11, 101, 201, n)]
                chan = OBS_NAMES[int(np.argmax(d[:101].max(axis=0)))]
                print(f"  episode {e['episode']}: max |wac sim - RLSchool| over steps 0-10 "
                      f"{cols[0]}, 0-100 {cols[1]} (worst channel {chan}), 0-200 {cols[2]}, "
                      f"0-{n - 1} {cols[3]}")


def pid_check(env, wac, config_path, config, seed, n_ep, nt, tmp):
    """This script's PID (docs/method.md §5.1) in RLSchool against `wac sim --controller pid`
    in wac's simulator, closed loop each, from the same start state."""
    pid = PidPolicy(Pid(config))
    print(f"\n[3] the nominal PID, closed loop: this script's in RLSchool against `wac sim "
          f"--controller pid` from the same start state ({n_ep} episodes, seed {seed})")
    for i in range(n_ep):
        e = fly_episode(env, pid, seed, i, nt, record=True)
        out = os.path.join(tmp, "pid.csv")
        cmd = [wac, "sim", "--config", config_path, "--controller", "pid",
               "--init-velocity", ",".join(repr(float(x)) for x in e["v0"]),
               "--init-rates", ",".join(repr(float(x)) for x in e["w0"]), "--out", out]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        header, rows = read_csv(out)
        sim = rows[:, [header.index(n) for n in OBS_NAMES]]
        cmd_cols = rows[1:, [header.index(f"cmd{k}") for k in range(4)]]
        live = np.array(e["record"]["obs"])
        n = min(len(sim), len(live))
        d = np.abs(sim[:n] - live[:n])
        du = np.abs(cmd_cols[: n - 1] - np.array(e["record"]["volts"])[: n - 1])
        print(f"  episode {i}: {n - 1} steps; max |obs wac - RLSchool| 0-100 {d[:101].max():.2e}, "
              f"all {d.max():.2e} (worst channel {OBS_NAMES[int(np.argmax(d.max(axis=0)))]}); "
              f"max |volts wac - this| 1-100 {du[:100].max():.2e}, all {du.max():.2e}")


def read_mcap_states(path):
    """The per-step vehicle states of a `wac eval --out` log (eval.mcap: uncompressed chunks,
    JSON messages): {topic: {episode: [state, ...] by step}} for every `/<model>/state`."""
    import struct
    with open(path, "rb") as fh:
        buf = fh.read()
    if buf[:8] != b"\x89MCAP0\r\n":
        sys.exit(f"{path}: not an MCAP file")

    def records(b, off, end):
        while off + 9 <= end:
            op = b[off]
            (ln,) = struct.unpack_from("<Q", b, off + 1)
            yield op, b[off + 9: off + 9 + ln]
            off += 9 + ln

    def string(b, o):
        (n,) = struct.unpack_from("<I", b, o)
        return b[o + 4: o + 4 + n].decode(), o + 4 + n

    chans, out = {}, {}

    def handle(op, body):
        if op == 4:  # channel
            (cid,) = struct.unpack_from("<H", body, 0)
            chans[cid] = string(body, 4)[0]
        elif op == 5:  # message
            (cid,) = struct.unpack_from("<H", body, 0)
            topic = chans[cid]
            if topic.endswith("/state"):
                m = json.loads(body[22:])
                out.setdefault(topic, {}).setdefault(m["episode"], []).append(m)

    for op, body in records(buf, 8, len(buf) - 8):
        if op == 6:  # chunk
            comp, o = string(body, 28)
            if comp:
                sys.exit(f"{path}: compressed chunks ({comp}) are not supported")
            (ln,) = struct.unpack_from("<Q", body, o)
            for op2, b2 in records(body, o + 8, o + 8 + ln):
                handle(op2, b2)
        else:
            handle(op, body)
    for eps in out.values():
        for v in eps.values():
            v.sort(key=lambda m: m["step"])
    return out


def paired(args, env, policy, nt, settle, target, band, success_fraction):
    """Fly from the start states of a `wac eval` log and compare step by step."""
    logs = read_mcap_states(args.starts_from)
    want = "/pid/state" if args.controller == "pid" else None
    topics = [t for t in logs if (t == want if want else t != "/pid/state")]
    if args.mcap_model:
        topics = [t for t in topics if t == f"/{args.mcap_model}/state"]
    if len(topics) != 1:
        sys.exit(f"{args.starts_from}: pick one of {sorted(logs)} with --mcap-model")
    wac_eps = logs[topics[0]]
    print(f"starts       from {args.starts_from} ({topics[0]}, {len(wac_eps)} episodes; the "
          "start kick as logged, rounded to 1e-6)")
    v = lambda d: [d["x"], d["y"], d["z"]]  # noqa: E731
    ours, theirs, gaps = [], [], []
    print("\n  per episode: max |position RLSchool - wac| (m) over steps 0-100 / 201-1000 / all; "
          "mean |dev| x / y / z, 201-1000, RLSchool and wac")
    for i in sorted(wac_eps)[: args.episodes]:
        w = wac_eps[i]
        start = (v(w[0]["velocity"]), v(w[0]["rates"]))
        e = fly_episode(env, policy, args.seed, i, nt, start=start)
        pos = np.array([v(m["position"]) for m in w])
        height = np.array([m["height"] for m in w])
        crashed = bool(w[-1]["terminated"])
        te = {"episode": i, "v0": np.array(start[0]), "w0": np.array(start[1]), "pos": pos,
              "height": height, "rewards": np.array([m["reward"] for m in w[1:]]),
              "crashed": crashed, "fault": None, "steps": len(w) - 1}
        ours.append(e)
        theirs.append(te)
        n = min(len(pos), len(e["pos"]))
        d = np.abs(e["pos"][:n] - pos[:n]).max(axis=1)
        gaps.append({"episode": i, "steps_compared": int(n), "max_0_100": float(d[:101].max()),
                     "max_all": float(d.max()), "crash_rlschool": e["crashed"],
                     "crash_wac": crashed})
        a = metrics([e], nt, settle, target, band, success_fraction)["per_episode"][0]
        b = metrics([te], nt, settle, target, band, success_fraction)["per_episode"][0]
        f = lambda x: " / ".join(f"{y:.4f}" for y in x)  # noqa: E731
        print(f"  {i:3d}  {d[:101].max():.1e} / {d[201:].max() if n > 201 else math.nan:.1e} / "
              f"{d.max():.1e}   {f(a['mean_abs'])}   {f(b['mean_abs'])}"
              + ("  crash RLSchool" if e["crashed"] else "") + ("  crash wac" if crashed else ""),
              flush=True)
    mo = metrics(ours, nt, settle, target, band, success_fraction)
    mt = metrics(theirs, nt, settle, target, band, success_fraction)
    print_metrics(mo, "RLSchool, from wac eval's start states")
    print_metrics(mt, "wac eval (from its log, positions rounded to 1e-6)")
    print(f"\n  largest |position RLSchool - wac| over every step of every episode: "
          f"{max(g['max_all'] for g in gaps):.2e} m")
    mo["position_gap"] = gaps
    return mo, mt


def ks_two_sample(a, b):
    """Two-sample Kolmogorov-Smirnov statistic D and its asymptotic p-value."""
    a, b = np.sort(a), np.sort(b)
    grid = np.concatenate([a, b])
    d = np.max(np.abs(np.searchsorted(a, grid, side="right") / len(a)
                      - np.searchsorted(b, grid, side="right") / len(b)))
    en = math.sqrt(len(a) * len(b) / (len(a) + len(b)))
    lam = (en + 0.12 + 0.11 / en) * d
    p = 2.0 * sum((-1) ** (k - 1) * math.exp(-2.0 * k * k * lam * lam) for k in range(1, 101))
    return float(d), float(min(max(p, 0.0), 1.0))


def check_kicks(args, env):
    """RLSchool's own reset draws against the start kicks of a `wac eval` log (step 0)."""
    logs = read_mcap_states(args.check_kicks)
    topic = sorted(logs)[0]
    wac = {"v": [], "w": []}
    for ep in logs[topic].values():
        m = ep[0]
        wac["v"].append([m["velocity"][k] for k in "xyz"])
        wac["w"].append([m["rates"][k] for k in "xyz"])
    n = len(wac["v"])
    ours = {"v": [], "w": []}
    for i in range(n):
        np.random.seed([args.seed, i])
        env.reset()
        ours["v"].append(np.array(env.simulator.global_velocity, dtype=np.float64))
        ours["w"].append(np.array(env.simulator.body_angular_velocity, dtype=np.float64))
    print(f"\nstart kicks: {n} RLSchool resets (np.random.seed([{args.seed}, i])) against the "
          f"{n} episode starts of {args.check_kicks} ({topic})")
    print("  quantity      RLSchool mean  std     wac mean  std     KS D    p")
    for key, name in (("v", "v"), ("w", "omega")):
        a, b = np.array(ours[key]), np.array(wac[key])
        for k, axis in enumerate("xyz"):
            d, p = ks_two_sample(a[:, k], b[:, k])
            print(f"  {name + '_' + axis:12s} {a[:, k].mean():+.4f}  {a[:, k].std():.4f}  "
                  f"{b[:, k].mean():+.4f}  {b[:, k].std():.4f}  {d:.4f}  {p:.3f}")
        d, p = ks_two_sample(np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1))
        print(f"  |{name}|{'':{11 - len(name)}s} {np.linalg.norm(a, axis=1).mean():+.4f}  "
              f"{np.linalg.norm(a, axis=1).std():.4f}  {np.linalg.norm(b, axis=1).mean():+.4f}  "
              f"{np.linalg.norm(b, axis=1).std():.4f}  {d:.4f}  {p:.3f}")


def shutil_which(cmd):
    import shutil
    return shutil.which(cmd) or (os.path.isfile(cmd) and os.access(cmd, os.X_OK))


# ----------------------------------------------------------------------------------------

def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.abspath(os.path.join(here, "..", ".."))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="checkpoint folder, model.safetensors or run folder")
    ap.add_argument("--episodes", type=int, default=50,
                    help="episodes to fly (with --starts-from: at most this many of the log's)")
    ap.add_argument("--seed", type=int, default=0,
                    help="episode i's kick: np.random.seed([SEED, i]) before RLSchool's reset")
    ap.add_argument("--controller", choices=["actor", "pid"], default="actor",
                    help="fly the checkpoint's actor (default) or the nominal PID of its config")
    ap.add_argument("--per-episode", action="store_true", help="print one line per episode")
    ap.add_argument("--json", help="write the metrics (and per-episode rows) here")
    ap.add_argument("--check-obs", action="store_true",
                    help="compare the observation and the sensor values with wac's instead")
    ap.add_argument("--check-episodes", type=int, default=3,
                    help="closed-loop episodes of --check-obs")
    ap.add_argument("--wac", default=os.environ.get("WAC_BIN", "wac"),
                    help="the wac binary for `wac sim` (default $WAC_BIN or wac)")
    ap.add_argument("--obs-dump", default=os.environ.get(
        "WAC_OBS_DUMP", os.path.join(root, "target", "peer-obs-dump", "release", "wac-obs-dump")),
        help="the wac-obs-dump binary (tests/peers/wac_obs_dump; default: built with "
             "--target-dir target/peer-obs-dump)")
    ap.add_argument("--fixtures", default=os.environ.get(
        "WAC_RLSCHOOL_FIXTURES", os.path.join(root, "..", "shared", "fixtures", "rlschool")),
        help="RLSchool recordings for --check-obs (default $WAC_RLSCHOOL_FIXTURES or "
             "../shared/fixtures/rlschool)")
    ap.add_argument("--starts-from", metavar="EVAL.mcap",
                    help="fly from the start states of a `wac eval --out` log instead (paired "
                         "with wac's episodes; set eval.mcap_episodes to log them all)")
    ap.add_argument("--mcap-model", help="the model's frame name in that log")
    ap.add_argument("--check-kicks", metavar="EVAL.mcap",
                    help="compare RLSchool's reset draws with the start kicks of a wac eval log")
    ap.add_argument("--force", action="store_true",
                    help="fly even if the checkpoint's airframe or task differs from RLSchool's")
    args = ap.parse_args()

    folder, model, config, arch, tensors = load_checkpoint(args.checkpoint)
    task, ev = config["task"], config.get("eval", {})
    nt = int(task["episode_steps"])
    env, _rls_env, quadrotorsim, _ = make_env(nt)
    print(f"checkpoint   {folder}")
    print(f"rlschool     {rlschool_version()} (Quadrotor(task='hovering_control', nt={nt}), "
          f"renderer not imported), numpy {np.__version__}, python {sys.version.split()[0]}")
    bad = check_config_against_rlschool(config, env, quadrotorsim)
    if bad:
        print("the checkpoint's configuration differs from RLSchool's:\n" + "\n".join(bad))
        if not args.force:
            sys.exit("refused (--force to fly anyway)")
    else:
        print("config       [airframe] and [task] constants equal RLSchool's config.json/env "
              "(target height = RLSchool's start point, z = p_z + 5)")

    builder, amap = ObsBuilder(config), ActionMap(config)
    if args.controller == "pid":
        policy = PidPolicy(Pid(config))
        label = "nominal PID (docs/method.md §5.1), flown in RLSchool"
    else:
        actor = Actor(arch, tensors)
        if actor.input_dim != builder.dim or actor.output_dim != 4:
            sys.exit(f"the actor maps {actor.input_dim} -> {actor.output_dim}; layout "
                     f"{builder.layout!r} needs {builder.dim} -> 4")
        policy = ActorPolicy(actor, builder, amap)
        label = "actor, flown in RLSchool"
        print(f"actor        {arch['sizes']} {arch['activations']}"
              + (" (tanh_fast approximated by np.tanh)" if actor.approx else ""))
    print(f"observation  layout {builder.layout!r} ({builder.dim} values), integral_max "
          f"{builder.imax}, target height {builder.target} m")
    print(f"action map   {amap.kind}: U_h {amap.u_h:.6f} V, s {amap.s} V, S - s {amap.c} V, "
          f"clipped to [{amap.lo}, {amap.hi}] V")

    if args.check_kicks:
        check_kicks(args, env)
        return
    if args.check_obs:
        check_obs(args, env, config, folder, model, policy, nt)
        return

    settle = int(ev.get("settle_steps", 200))
    success_fraction = float(ev.get("success_fraction", 0.95))
    if args.starts_from:
        mo, mt = paired(args, env, policy, nt, settle, float(task["target_height"]),
                        float(task["band"]), success_fraction)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"rlschool": mo, "wac": mt, "checkpoint": folder,
                           "controller": args.controller, "starts_from": args.starts_from},
                          fh, indent=1)
        return
    print(f"episodes     {args.episodes}, seed {args.seed} (episode i: "
          f"np.random.seed([{args.seed}, i]) then env.reset())")
    target, band = float(task["target_height"]), float(task["band"])
    if args.per_episode:
        print(f"\n  per episode, steps {settle + 1}-{nt}: mean |dev| and max |dev| per axis (m), "
              "time in band, horizontal hold")
        print("   ep steps crash return  |x|    |y|    |z|    max|x| max|y| max|z|  band  hold")
    eps = []
    for i in range(args.episodes):
        eps.append(fly_episode(env, policy, args.seed, i, nt))
        if args.per_episode:
            p = metrics(eps[-1:], nt, settle, target, band, success_fraction)["per_episode"][0]
            mx, mn = p["max_abs"], p["mean_abs"]
            print(f"  {p['episode']:3d} {p['steps']:5d} {'yes' if p['crashed'] else 'no':>5} "
                  f"{p['return']:6.0f}  {mn[0]:.4f} {mn[1]:.4f} {mn[2]:.4f}  {mx[0]:.3f}  "
                  f"{mx[1]:.3f}  {mx[2]:.3f}  {p['time_in_band']:.3f} "
                  f"{p['horizontal_hold']:.3f}" + (f"  {p['fault']}" if p["fault"] else ""),
                  flush=True)
    m = metrics(eps, nt, settle, target, band, success_fraction)
    print_metrics(m, f"{label}: {args.episodes} episodes, statistics over steps "
                     f"{settle + 1}-{nt} pooled as `wac eval`")
    if args.json:
        m["checkpoint"] = folder
        m["controller"] = args.controller
        m["seed"] = args.seed
        m["rlschool"] = rlschool_version()
        with open(args.json, "w") as fh:
            json.dump(m, fh, indent=1)


if __name__ == "__main__":
    main()
