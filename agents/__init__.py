"""Re-adhesion controllers with the stable-baselines3 predictor protocol (baselines and RL policies)."""
