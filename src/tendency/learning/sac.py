"""The stable-baselines3 SAC of a learner, built from the run's ``sac`` and ``training`` settings."""
from __future__ import annotations

import io

from tendency.learning.config import LearningConfig, sb3_ent_coef


def make_sac(vec_env, learning: LearningConfig, seed: int):
    from stable_baselines3 import SAC

    s, t = learning.sac, learning.training
    return SAC(
        "MlpPolicy", vec_env, learning_rate=s.learning_rate, buffer_size=s.buffer_size,
        learning_starts=s.learning_starts, batch_size=s.batch_size, tau=s.tau, gamma=s.gamma,
        train_freq=s.train_freq, gradient_steps=s.gradient_steps, ent_coef=sb3_ent_coef(s.ent_coef),
        target_entropy="auto" if s.target_entropy is None else s.target_entropy,
        policy_kwargs=dict(net_arch=dict(pi=list(s.actor_layers), qf=list(s.critic_layers)), n_critics=2),
        stats_window_size=t.moving_average_episodes, seed=seed, device="cpu", verbose=0,
    )


def load_sac(data: bytes, vec_env):
    """A SAC model saved mid-run; ``force_reset=False`` keeps the env's episode going (it is restored separately)."""
    from stable_baselines3 import SAC

    return SAC.load(io.BytesIO(data), env=vec_env, device="cpu", force_reset=False)
