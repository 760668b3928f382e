"""CleanRL-style single-file PPO (continuous actions) on MecanumTrackAgent-v0, by id.

After CleanRL's ``ppo_continuous_action.py`` (Huang et al., 2022), for Gymnasium 1.x: Gymnasium's
vector env with same-step autoreset, episode statistics, clipped actions and normalised rewards; the
id's observations are already scaled. Nothing here knows the robot: any continuous-action id trains.

    PYTHONPATH=. python examples/ppo_continuous_action.py --total-timesteps 200000 --seed 1
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions.normal import Normal

import mecanum_env  # noqa: F401  (registers the ids)


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env-id", default="MecanumTrackAgent-v0")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--total-timesteps", type=int, default=200_000)
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--num-steps", type=int, default=256, help="steps per env per rollout")
    ap.add_argument("--learning-rate", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--gae-lambda", type=float, default=0.95)
    ap.add_argument("--num-minibatches", type=int, default=4)
    ap.add_argument("--update-epochs", type=int, default=10)
    ap.add_argument("--clip-coef", type=float, default=0.2)
    ap.add_argument("--ent-coef", type=float, default=0.0)
    ap.add_argument("--vf-coef", type=float, default=0.5)
    ap.add_argument("--max-grad-norm", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    return ap.parse_args()


def layer(i: int, o: int, std: float = np.sqrt(2)) -> nn.Linear:
    lin = nn.Linear(i, o)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, 0.0)
    return lin


class Agent(nn.Module):
    def __init__(self, n_obs: int, n_act: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(layer(n_obs, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, 1, 1.0))
        self.actor_mean = nn.Sequential(layer(n_obs, 64), nn.Tanh(), layer(64, 64), nn.Tanh(), layer(64, n_act, 0.01))
        self.actor_logstd = nn.Parameter(torch.zeros(1, n_act))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def act(self, x: torch.Tensor, action: torch.Tensor | None = None):
        mean = self.actor_mean(x)
        dist = Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.ClipAction(envs)
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    n_obs, n_act = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    agent = Agent(n_obs, n_act)
    opt = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    T, N = args.num_steps, args.num_envs
    batch = T * N
    mb = batch // args.num_minibatches
    obs_b, act_b = torch.zeros(T, N, n_obs), torch.zeros(T, N, n_act)
    logp_b, rew_b, done_b, val_b = (torch.zeros(T, N) for _ in range(4))
    obs, _ = envs.reset(seed=args.seed)
    next_obs, next_done = torch.tensor(obs), torch.zeros(N)
    step, t0, returns = 0, time.time(), []
    for update in range(1, args.total_timesteps // batch + 1):
        opt.param_groups[0]["lr"] = args.learning_rate * (1.0 - (update - 1) / (args.total_timesteps // batch))
        for t in range(T):
            step += N
            obs_b[t], done_b[t] = next_obs, next_done
            with torch.no_grad():
                action, logp, _, value = agent.act(next_obs)
            val_b[t], act_b[t], logp_b[t] = value.flatten(), action, logp
            obs, reward, term, trunc, info = envs.step(action.numpy())
            rew_b[t] = torch.tensor(reward, dtype=torch.float32)
            # a truncated episode is bootstrapped from its final observation's value, as SB3 does
            if trunc.any():
                final = np.stack([info["final_obs"][i] for i in np.flatnonzero(trunc)])
                with torch.no_grad():
                    boot = agent.value(torch.tensor(final, dtype=torch.float32)).flatten()
                rew_b[t, torch.tensor(np.flatnonzero(trunc))] += args.gamma * boot
            next_obs, next_done = torch.tensor(obs), torch.tensor(term | trunc, dtype=torch.float32)
            if "episode" in info:
                returns += info["episode"]["r"][info["_episode"]].tolist()
        with torch.no_grad():  # generalised advantage estimation
            next_value = agent.value(next_obs).flatten()
            adv, last = torch.zeros(T, N), torch.zeros(N)
            for t in reversed(range(T)):
                nonterm = 1.0 - (next_done if t == T - 1 else done_b[t + 1])
                nv = next_value if t == T - 1 else val_b[t + 1]
                delta = rew_b[t] + args.gamma * nv * nonterm - val_b[t]
                adv[t] = last = delta + args.gamma * args.gae_lambda * nonterm * last
            ret_b = adv + val_b
        b_obs, b_act = obs_b.reshape(batch, n_obs), act_b.reshape(batch, n_act)
        b_logp, b_adv, b_ret = logp_b.reshape(-1), adv.reshape(-1), ret_b.reshape(-1)
        for _ in range(args.update_epochs):
            for idx in torch.randperm(batch).split(mb):
                _, logp, ent, value = agent.act(b_obs[idx], b_act[idx])
                ratio = (logp - b_logp[idx]).exp()
                a = b_adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((value.flatten() - b_ret[idx]) ** 2).mean()
                loss = pg - args.ent_coef * ent.mean() + args.vf_coef * v_loss
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                opt.step()
        recent = np.mean(returns[-20:]) if returns else float("nan")
        print(f"step {step:>8}  episodes {len(returns):>4}  mean return (last 20) {recent:>10.1f}  "
              f"{step / (time.time() - t0):.0f} steps/s", flush=True)
    envs.close()


if __name__ == "__main__":
    main()
