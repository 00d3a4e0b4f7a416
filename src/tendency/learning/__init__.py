"""Learning the driving tendency: features ``s^eps``, reward, the tendency env, SAC training, checkpoints.

``features``, ``reward`` and ``env`` need neither torch nor casadi (the env receives its agent);
``train`` and ``policy`` bring in stable-baselines3 when they are used.
"""
from __future__ import annotations

from tendency.learning.config import FeatureConfig, LearningConfig, RewardConfig, SacSettings, TrainingSettings
from tendency.learning.features import feature_names, tendency_features
from tendency.learning.reward import preferred_lane, proximity_penalty, speed_reward, tendency_reward

__all__ = ["FeatureConfig", "LearningConfig", "RewardConfig", "SacSettings", "TrainingSettings", "feature_names",
           "preferred_lane", "proximity_penalty", "speed_reward", "tendency_features", "tendency_reward"]
