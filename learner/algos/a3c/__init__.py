"""LSTM-A3C (thesis 4.2, 5.4), all of it in this folder. What every process of a run needs:
config.py (its section, [a3c]), networks.py (its head), acting.py (its sampling rule),
registered by plugin.py. What only the learner needs: losses.py (the actor-critic loss and
n-step returns), vtrace.py (V-trace, IMPALA's off-policy correction), rollouts.py (admitted
chunks become rollouts with their stacks rebuilt), trainer.py (the update and the trainer), and
algorithm.py, its record in the registry. Importing this package imports neither half."""
