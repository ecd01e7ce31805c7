"""The learners: the SB3 DQN with behaviour regimes, behaviour cloning into the same network,
the regimes as data, checkpoint loading with clear errors, and the policies commands can run."""
