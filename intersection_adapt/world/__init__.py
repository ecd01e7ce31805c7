"""The simulated world: the highway-env crossing scene, its env and factory, the gap geometry,
the rules as a reward wrapper, and the rule-based expert. No stable-baselines3 import here."""
