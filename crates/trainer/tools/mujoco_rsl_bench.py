"""The trainer's speed reference, run on this machine: the skating task in MuJoCo with rsl_rl's PPO,
timed the way `skate-train bench` times the Rust trainer, so that the two are compared on one
host instead of against a figure measured on another.

The robot is the simulator's own, written out by `cargo run --release -p skate-sim --example
mjcf -- --out skate_go1.xml` (the same 17 bodies, 16 hinges, masses, inertias and contact
shapes, the PD of eq. 4 as MuJoCo position actuators inside mj_step, 5 ms physics steps, 4 per
policy step). The task is the Rust environment's in kind: 256 environments, Table I's 48
observations plus the 2 gait-clock inputs, commands resampled every 200 policy steps, the
tracking, velocity, torque, acceleration, action-rate and orientation rewards, tilt and height
failures, 1000-step timeouts with randomised first episodes. The trainer is rsl_rl's
OnPolicyRunner and PPO with the Rust trainer's settings: [128, 128, 128] ELU actor and critic,
24 steps per environment, 5 epochs of 4 minibatches, observation normalisation, and the same
left-right mirror augmentation (rsl_rl's symmetry extension), so the update works on the same
number of rows.

The environments are stepped by `--threads` Python threads over contiguous blocks (mj_step
releases the GIL), each thread also copying its robots' state out; rewards, observations and
resets are numpy over all environments; torch uses `--threads` threads.

Install (PyPI): python3 -m venv V && V/bin/pip install mujoco==4.2.0 rsl-rl-lib==5.5.2 torch==2.9.1
Usage: V/bin/python mujoco_rsl_bench.py skate_go1.xml [--iterations 10] [--threads 2]
           [--no-mirror] [--skip-mirror-logging] [--json]
       V/bin/python mujoco_rsl_bench.py skate_go1.xml --check
Prints, after two warm-up iterations: collection env steps/s, PPO update rollout samples/s and
end-to-end env steps/s, the episodes and falls of the timed iterations, and the physics alone
(`physics_alone`: us per robot physics step as `group_bench --sizes 1` times rapier's, and
policy steps/s of 256 environments on all threads). `--check` prints instead what the
simulator's physics tests check (standing height; with a psi = 0 model, rolling and sideways
launches). rsl_rl computes the mirror loss on every minibatch for its log whenever symmetry is
configured, even when it does not train on it; `--skip-mirror-logging` leaves that pass out.
"""
import argparse
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch
from tensordict import TensorDict

POLICY_DT = 0.02
DECIMATION = 4
ACTION_SCALE = 0.25
EPISODE = 1000
COMMAND_EVERY = 200
CLOCK_PERIOD = 0.4
OBS_DIM = 50
# Left-right mirror (crates/sim/src/mirror.rs): legs FR<->FL, RR<->RL, hip angles negated.
MIRROR_LEG = [1, 0, 3, 2]


def mirror_maps():
    act_idx = np.array([MIRROR_LEG[j // 3] * 3 + j % 3 for j in range(12)])
    act_sign = np.array([-1.0 if j % 3 == 0 else 1.0 for j in range(12)])
    obs_idx = np.arange(OBS_DIM)
    obs_sign = np.ones(OBS_DIM)
    obs_sign[[1, 3, 5, 7, 8, 10]] = -1.0
    for block in (12, 24, 36):
        obs_idx[block:block + 12] = block + act_idx
        obs_sign[block:block + 12] = act_sign
    obs_sign[48:] = -1.0
    return (torch.tensor(obs_idx), torch.tensor(obs_sign, dtype=torch.float32),
            torch.tensor(act_idx), torch.tensor(act_sign, dtype=torch.float32))


OBS_IDX, OBS_SIGN, ACT_IDX, ACT_SIGN = mirror_maps()


def mirror(env=None, obs=None, actions=None):
    """rsl_rl's data_augmentation_func: the batch followed by its mirror image."""
    obs_aug = None
    if obs is not None:
        o = obs["policy"]
        obs_aug = TensorDict({"policy": torch.cat([o, o[:, OBS_IDX] * OBS_SIGN])},
                             batch_size=[2 * o.shape[0]])
    act_aug = None
    if actions is not None:
        act_aug = torch.cat([actions, actions[:, ACT_IDX] * ACT_SIGN])
    return obs_aug, act_aug


def rotate_inv(quat, v):
    """Rotates world vectors v (N, 3) into the frames of quaternions quat (N, 4, w x y z)."""
    w, u = quat[:, :1], -quat[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class MujocoSkateEnv:
    """rsl_rl's VecEnv over `num_envs` MuJoCo copies of the skating robot."""

    def __init__(self, model_path, num_envs, threads, seed):
        self.model = mujoco.MjModel.from_xml_path(model_path)
        # qpos / qvel addresses of the actuated joints, in the actuators' (canonical) order.
        joints = self.model.actuator_trnid[:, 0]
        self.qpos_j = self.model.jnt_qposadr[joints]
        self.qvel_j = self.model.jnt_dofadr[joints]
        if len(joints) != 12:
            raise SystemExit(f"{model_path}: {len(joints)} actuators, expected 12")
        self.num_envs = num_envs
        self.num_actions = 12
        self.max_episode_length = EPISODE
        self.device = "cpu"
        self.cfg = {}
        self.rng = np.random.default_rng(seed)
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        for d in self.datas:
            mujoco.mj_resetDataKeyframe(self.model, d, 0)
        self.pool = ThreadPoolExecutor(threads)
        self.blocks = [range(i * num_envs // threads, (i + 1) * num_envs // threads)
                       for i in range(threads)]
        n = num_envs
        self.qpos = np.zeros((n, self.model.nq))
        self.qvel = np.zeros((n, self.model.nv))
        self.tau = np.zeros((n, 12))
        self.ctrl = np.zeros((n, 12))
        self.actions = np.zeros((n, 12))
        self.last_actions = np.zeros((n, 12))
        self.last_qd = np.zeros((n, 12))
        self.cmd = np.zeros((n, 3))
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.steps = np.zeros(n, dtype=np.int64)
        self.falls = 0
        self.episodes = 0
        self.resample(np.arange(n))
        self._gather(range(n))
        self.obs = self._observe(self._kinematics())

    def resample(self, ids):
        speed = self.rng.uniform(0.0, 1.5, len(ids))
        heading = self.rng.uniform(-np.pi, np.pi, len(ids))
        self.cmd[ids, 0] = speed * np.cos(heading)
        self.cmd[ids, 1] = speed * np.sin(heading)
        self.cmd[ids, 2] = self.rng.uniform(-1.0, 1.0, len(ids))

    def _gather(self, block):
        for i in block:
            d = self.datas[i]
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.tau[i] = d.actuator_force

    def _step_block(self, block):
        m = self.model
        for i in block:
            d = self.datas[i]
            d.ctrl[:] = self.ctrl[i]
            mujoco.mj_step(m, d, DECIMATION)
        self._gather(block)

    def _kinematics(self):
        """The trunk's linear and angular velocity and the gravity direction, in its frame."""
        quat = self.qpos[:, 3:7]
        v = rotate_inv(quat, self.qvel[:, 0:3])
        w = self.qvel[:, 3:6]  # a free joint's angular velocity is in the body frame
        g = rotate_inv(quat, np.tile([0.0, 0.0, -1.0], (self.num_envs, 1)))
        return v, w, g

    def _observe(self, kinematics):
        v, w, g = kinematics
        phase = 2 * np.pi * ((self.steps * POLICY_DT / CLOCK_PERIOD) % 1.0)
        obs = np.concatenate([
            2.0 * v, 0.25 * w, 2.0 * self.cmd[:, :2], 0.25 * self.cmd[:, 2:3], g,
            self.qpos[:, self.qpos_j], 0.05 * self.qvel[:, self.qvel_j], self.actions,
            np.sin(phase)[:, None], np.cos(phase)[:, None],
        ], axis=1)
        return TensorDict({"policy": torch.as_tensor(obs, dtype=torch.float32)},
                          batch_size=[self.num_envs])

    def get_observations(self):
        return self.obs

    def step(self, actions):
        self.last_actions = self.actions
        self.actions = np.clip(actions.numpy().astype(np.float64), -100.0, 100.0)
        self.ctrl = ACTION_SCALE * self.actions
        list(self.pool.map(self._step_block, self.blocks))
        self.steps += 1
        kinematics = self._kinematics()
        v, w, g = kinematics
        qd = self.qvel[:, self.qvel_j]
        lin_err = np.sum((self.cmd[:, :2] - v[:, :2]) ** 2, axis=1)
        yaw_err = (self.cmd[:, 2] - w[:, 2]) ** 2
        reward = POLICY_DT * (
            1.0 * np.exp(-lin_err / 0.25) + 0.5 * np.exp(-yaw_err / 0.25)
            - 2.0 * v[:, 2] ** 2 - 0.05 * np.sum(w[:, :2] ** 2, axis=1)
            - 1e-4 * np.sum(self.tau ** 2, axis=1)
            - 2.5e-7 * np.sum(((qd - self.last_qd) / POLICY_DT) ** 2, axis=1)
            - 0.01 * np.sum((self.actions - self.last_actions) ** 2, axis=1)
            - 1.0 * np.sum(g[:, :2] ** 2, axis=1)
        )
        self.last_qd = qd
        tilt = np.arccos(np.clip(-g[:, 2], -1.0, 1.0))
        fell = (tilt > 1.0) | (self.qpos[:, 2] < 0.15)
        reward = reward - 10.0 * fell
        self.episode_length_buf += 1
        timeout = (self.episode_length_buf >= EPISODE).numpy() & ~fell
        done = fell | timeout
        self.falls += int(fell.sum())
        self.episodes += int(done.sum())
        change = np.nonzero((self.steps % COMMAND_EVERY == 0) & ~done)[0]
        if len(change):
            self.resample(change)
        ids = np.nonzero(done)[0]
        if len(ids):
            for i in ids:
                d = self.datas[i]
                mujoco.mj_resetDataKeyframe(self.model, d, 0)
                d.qpos[self.qpos_j] += self.rng.uniform(-0.1, 0.1, 12)
                mujoco.mj_forward(self.model, d)
            self._gather(ids)
            self.actions[ids] = 0.0
            self.last_qd[ids] = 0.0
            self.steps[ids] = 0
            self.episode_length_buf[torch.as_tensor(ids)] = 0
            self.resample(ids)
            kinematics = self._kinematics()  # the reset robots' new state
        self.obs = self._observe(kinematics)
        extras = {"time_outs": torch.as_tensor(timeout), "log": {}}
        return (self.obs, torch.as_tensor(reward, dtype=torch.float32),
                torch.as_tensor(done, dtype=torch.long), extras)


def train_cfg(mirror_rows):
    mlp = {"class_name": "rsl_rl.models.MLPModel", "hidden_dims": [128, 128, 128],
           "activation": "elu", "obs_normalization": True}
    return {
        "num_steps_per_env": 24,
        "save_interval": 10 ** 9,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "actor": {**mlp, "distribution_cfg": {
            "class_name": "rsl_rl.modules.distribution.GaussianDistribution", "init_std": 0.3}},
        "critic": dict(mlp),
        "algorithm": {
            "class_name": "rsl_rl.algorithms.PPO", "num_learning_epochs": 5,
            "num_mini_batches": 4, "learning_rate": 3e-4, "schedule": "adaptive",
            "desired_kl": 0.01, "entropy_coef": 0.01, "max_grad_norm": 1.0,
            "symmetry_cfg": ({"data_augmentation_func": mirror, "use_data_augmentation": True}
                             if mirror_rows else None),
        },
    }


def physics_alone(model_path, threads, steps=300, robots=64):
    """The physics alone, as rapier's is timed. One thread: `robots` robots, each in its own
    MjData, under group_bench's random policy (targets 0.25 a around the default pose, a an
    AR(1) process a <- 0.9 a + 0.3 U(-1, 1)), a robot that tips over or sinks put back standing:
    us per robot physics step, the figure `cargo run --release -p skate-sim --example
    group_bench -- --sizes 1` gives for rapier (here with the Python loop around each mj_step
    call inside the timing). Then 256 environments on all threads, mj_step and the state copy
    only: policy steps/s."""
    env = MujocoSkateEnv(model_path, max(robots, 256), threads, seed=1)
    rng = np.random.default_rng(0)
    datas = env.datas[:robots]
    acts = np.zeros((robots, 12))

    def run(n):
        nonlocal acts
        for _ in range(n):
            acts = 0.9 * acts + 0.3 * rng.uniform(-1.0, 1.0, acts.shape)
            for d, a in zip(datas, acts):
                d.ctrl[:] = ACTION_SCALE * a
                mujoco.mj_step(env.model, d, DECIMATION)
                # group_bench's reset: the trunk's up axis below z = 0.5, or the trunk sunk.
                if d.qpos[2] < 0.15 or 1.0 - 2.0 * (d.qpos[4] ** 2 + d.qpos[5] ** 2) < 0.5:
                    mujoco.mj_resetDataKeyframe(env.model, d, 0)

    run(20)  # group_bench's warm-up
    t = time.perf_counter()
    run(steps)
    one = (time.perf_counter() - t) / (steps * robots * DECIMATION) * 1e6
    env.ctrl = ACTION_SCALE * 0.3 * rng.standard_normal((env.num_envs, 12))
    n = 50
    t = time.perf_counter()
    for _ in range(n):
        list(env.pool.map(env._step_block, env.blocks))
    many = env.num_envs * n / (time.perf_counter() - t)
    return one, many


def check_model(model_path):
    """What the simulator's physics tests check, on the MJCF: the standing height after 2 s,
    and, for a model written with psi = 0 (wheels along x), a 1.5 m/s launch along x after 2 s
    (speed kept, wheel spin against v / r) and a 0.5 m/s sideways launch after 0.5 s."""
    m = mujoco.MjModel.from_xml_path(model_path)
    d = mujoco.MjData(m)
    wheels = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
              and j not in set(m.actuator_trnid[:, 0])]
    radius = max(m.geom_size[g][0] for g in range(m.ngeom)
                 if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE)

    def settled():
        mujoco.mj_resetDataKeyframe(m, d, 0)
        for _ in range(400):
            mujoco.mj_step(m, d)

    settled()
    z0 = m.key_qpos[0][2]
    res = {"keyframe_height": float(z0), "height_after_2s": float(d.qpos[2])}
    d.qvel[0] = 1.5
    for _ in range(400):
        mujoco.mj_step(m, d)
    spin = [abs(d.qvel[m.jnt_dofadr[j]]) * radius for j in wheels]
    res["launch_x_vx_after_2s"] = float(d.qvel[0])
    res["wheel_rim_speed_over_vx"] = [float(s / d.qvel[0]) for s in spin]
    settled()
    d.qvel[1] = 0.5
    for _ in range(100):
        mujoco.mj_step(m, d)
    res["launch_y_vy_after_0.5s"] = float(d.qvel[1])
    res["note"] = ("the launches test rolling and sideways friction only on a psi = 0 model "
                   "(wheels along x); on another design they are just what happens")
    return res


def main():
    from rsl_rl.runners import OnPolicyRunner

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model", help="the MJCF written by `cargo run -p skate-sim --example mjcf`")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-mirror", action="store_true",
                    help="no mirror augmentation (the Rust trainer's `symmetry_augmentation = false`)")
    ap.add_argument("--skip-mirror-logging", action="store_true",
                    help="skip the mirror loss rsl_rl computes for its log on every minibatch even "
                         "when it does not train on it (the Rust update has no such pass)")
    ap.add_argument("--check", action="store_true",
                    help="only print what the simulator's physics tests check, on this model")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not os.path.exists(args.model):
        ap.error(f"{args.model} does not exist: write it with "
                 "`cargo run --release -p skate-sim --example mjcf -- --out FILE`")
    if args.check:
        print(json.dumps(check_model(args.model)))
        return
    if args.iterations < 1 or args.threads < 1 or args.envs < args.threads:
        ap.error("--iterations and --threads must be at least 1, --envs at least --threads")
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = MujocoSkateEnv(args.model, args.envs, args.threads, args.seed)
    runner = OnPolicyRunner(env, train_cfg(not args.no_mirror), log_dir=None, device="cpu")
    if args.skip_mirror_logging and runner.alg.symmetry is not None:
        runner.alg.symmetry.compute_loss = lambda *a, **kw: torch.zeros(())
    # The runner's per-iteration clocks, as rsl-rl-lib 5.5.2's Logger.log receives them, and
    # the environment's episode counts at each iteration's end.
    times = []
    counts = []

    def log(**kw):
        times.append((kw["collect_time"], kw["learn_time"]))
        counts.append((env.episodes, env.falls))

    runner.logger.log = log
    warmup = 2
    t0 = time.perf_counter()
    # As the Rust environment does, first episodes start at random points of their 1000 steps.
    runner.learn(args.iterations + warmup, init_at_random_ep_len=True)
    wall = time.perf_counter() - t0
    timed = times[warmup:]
    collect = sum(c for c, _ in timed)
    learn = sum(u for _, u in timed)
    samples = args.envs * 24 * len(timed)
    one, many = physics_alone(args.model, args.threads)
    res = {
        "mujoco": mujoco.__version__, "torch": torch.__version__, "envs": args.envs,
        "threads": args.threads, "iterations": len(timed), "mirror": not args.no_mirror,
        "mirror_logging": not (args.no_mirror or args.skip_mirror_logging),
        "episodes_timed": counts[-1][0] - counts[warmup - 1][0],
        "falls_timed": counts[-1][1] - counts[warmup - 1][1],
        "collection_env_steps_per_s": samples / collect,
        "update_samples_per_s": samples / learn,
        "end_to_end_env_steps_per_s": samples / (collect + learn),
        "physics_us_per_step_one_robot": one, "physics_policy_steps_per_s": many,
        "wall_s": wall,
    }
    mirror_label = (", no mirror" if args.no_mirror
                    else ", mirror rows without the logging pass" if args.skip_mirror_logging
                    else ", mirror rows")
    if args.json:
        print(json.dumps(res))
    else:
        print(f"MuJoCo {res['mujoco']} + rsl_rl PPO, {args.envs} envs, {args.threads} threads, "
              f"{len(timed)} iterations{mirror_label}: collection {res['collection_env_steps_per_s']:.0f} env "
              f"steps/s, PPO update {res['update_samples_per_s']:.0f} rollout samples/s "
              f"(5 epochs), end to end {res['end_to_end_env_steps_per_s']:.0f} env steps/s")
        print(f"episodes in the timed iterations: {res['episodes_timed']}, falls {res['falls_timed']}")
        print(f"physics alone: {one:.1f} us per robot physics step (64 robots, one thread), "
              f"{many:.0f} policy steps/s (256 envs on {args.threads} threads)")


if __name__ == "__main__":
    main()
