"""DQN (thesis 4.1, 5.3, 5.4), all of it in this folder. What every process of a run needs:
config.py (its section, [dqn]), networks.py (its heads), acting.py (their epsilon-greedy rule),
registered by plugin.py. What only the learner needs: losses.py (TD targets and the loss),
replay.py (the replay memory, each frame stored once), assembler.py (admitted chunks become
replay transitions), trainer.py (the update step and the trainer: replay ratio, epsilon
schedule), and algorithm.py, its record in the registry. Importing this package imports
neither half."""
