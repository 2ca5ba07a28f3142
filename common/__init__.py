"""Pieces shared by the actor and the learner: config, preprocessing, networks, sockets."""
