"""DQN (thesis 4.1, 5.3, 5.4), all of it in this folder. What every process of a run needs:
config.py (its section, [dqn]), networks.py (its heads), acting.py (their epsilon-greedy rule),
registered by plugin.py. What only the learner needs: losses.py (TD targets and the loss),
update.py (the update step: the networks, their optimizer, one update), the replay memory
(replay.py, each frame stored once, composing frame_ring.py: the frames, transitions.py: the
transitions and their n-step links, and sampling.py: the draws; device_replay.py and
compressed_replay.py: its ring on the learner's device or packed; priorities.py and sumtree.py:
prioritized replay; frame_snapshot.py: a raw ring's snapshot streamed to its file),
assembler.py (admitted chunks become replay transitions), trainer.py (the trainer, composing
the update step, the replay as replay_setup.py builds it, batches.py: the batches updates take,
pace.py: learning start and the replay ratio, and exploration.py: the epsilon schedule), and
algorithm.py, its record in the registry. Importing this package imports neither half."""
