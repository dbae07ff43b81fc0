"""Issue 3's speed reference, run on this machine: the skating task in MuJoCo with rsl_rl's PPO,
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
Usage: V/bin/python mujoco_rsl_bench.py skate_go1.xml [--iterations 10] [--threads 2] [--json]
Prints, after two warm-up iterations: collection env steps/s, PPO update rollout samples/s and
end-to-end env steps/s, and the physics alone (us per physics step of one robot, policy steps/s
of 256 environments on all threads).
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
# qpos / qvel indices of the 12 actuated joints: the free joint, then per leg hip, thigh, calf,
# wheel.
QPOS_J = np.array([7 + 4 * leg + k for leg in range(4) for k in range(3)])
QVEL_J = QPOS_J - 1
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
        self.resample(np.arange(n))
        self._gather(range(n))
        self.obs = self._observe()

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

    def _observe(self):
        quat = self.qpos[:, 3:7]
        v = rotate_inv(quat, self.qvel[:, 0:3])
        w = self.qvel[:, 3:6]  # a free joint's angular velocity is in the body frame
        g = rotate_inv(quat, np.tile([0.0, 0.0, -1.0], (self.num_envs, 1)))
        phase = 2 * np.pi * ((self.steps * POLICY_DT / CLOCK_PERIOD) % 1.0)
        obs = np.concatenate([
            2.0 * v, 0.25 * w, 2.0 * self.cmd[:, :2], 0.25 * self.cmd[:, 2:3], g,
            self.qpos[:, QPOS_J], 0.05 * self.qvel[:, QVEL_J], self.actions,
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
        quat = self.qpos[:, 3:7]
        v = rotate_inv(quat, self.qvel[:, 0:3])
        w = self.qvel[:, 3:6]
        g = rotate_inv(quat, np.tile([0.0, 0.0, -1.0], (self.num_envs, 1)))
        qd = self.qvel[:, QVEL_J]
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
        change = np.nonzero((self.steps % COMMAND_EVERY == 0) & ~done)[0]
        if len(change):
            self.resample(change)
        ids = np.nonzero(done)[0]
        if len(ids):
            for i in ids:
                d = self.datas[i]
                mujoco.mj_resetDataKeyframe(self.model, d, 0)
                d.qpos[QPOS_J] += self.rng.uniform(-0.1, 0.1, 12)
                mujoco.mj_forward(self.model, d)
            self._gather(ids)
            self.actions[ids] = 0.0
            self.last_qd[ids] = 0.0
            self.steps[ids] = 0
            self.episode_length_buf[torch.as_tensor(ids)] = 0
            self.resample(ids)
        self.obs = self._observe()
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


def physics_alone(model_path, threads, steps=200):
    """sim-bench's two figures for MuJoCo: one robot on one thread, and 256 environments."""
    env = MujocoSkateEnv(model_path, 256, threads, seed=1)
    rng = np.random.default_rng(2)
    d = env.datas[0]
    t = time.perf_counter()
    for _ in range(steps):
        d.ctrl[:] = ACTION_SCALE * 0.3 * rng.standard_normal(12)
        mujoco.mj_step(env.model, d, DECIMATION)
    one = (time.perf_counter() - t) / (steps * DECIMATION) * 1e6
    env.ctrl = ACTION_SCALE * 0.3 * rng.standard_normal((256, 12))
    t = time.perf_counter()
    for _ in range(steps // 4):
        list(env.pool.map(env._step_block, env.blocks))
    many = 256 * (steps // 4) / (time.perf_counter() - t)
    return one, many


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
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not os.path.exists(args.model):
        ap.error(f"{args.model} does not exist: write it with "
                 "`cargo run --release -p skate-sim --example mjcf -- --out FILE`")
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = MujocoSkateEnv(args.model, args.envs, args.threads, args.seed)
    runner = OnPolicyRunner(env, train_cfg(not args.no_mirror), log_dir=None, device="cpu")
    times = []
    runner.logger.log = lambda **kw: times.append((kw["collect_time"], kw["learn_time"]))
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
        "collection_env_steps_per_s": samples / collect,
        "update_samples_per_s": samples / learn,
        "end_to_end_env_steps_per_s": samples / (collect + learn),
        "physics_us_per_step_one_robot": one, "physics_policy_steps_per_s": many,
        "wall_s": wall,
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(f"MuJoCo {res['mujoco']} + rsl_rl PPO, {args.envs} envs, {args.threads} threads, "
              f"{len(timed)} iterations{'' if not args.no_mirror else ', no mirror'}: collection {res['collection_env_steps_per_s']:.0f} env "
              f"steps/s, PPO update {res['update_samples_per_s']:.0f} rollout samples/s "
              f"(5 epochs), end to end {res['end_to_end_env_steps_per_s']:.0f} env steps/s")
        print(f"physics alone: {one:.1f} us per physics step (one robot, one thread), "
              f"{many:.0f} policy steps/s ({args.envs} envs on {args.threads} threads)")


if __name__ == "__main__":
    main()
