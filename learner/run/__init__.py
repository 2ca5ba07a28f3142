"""What of a run outlives its learner process, and its figures: counters, checkpoints, run directories, metrics, epochs and their evaluations."""
