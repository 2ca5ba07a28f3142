"""The central learner: receives experience, keeps the replay memory, trains, broadcasts weights."""
