"""Floor 4: baselines (scripted picker, random policy, evaluation, PPO training)."""
