"""Learned controllers: PettingZoo environments over the in-process simulation, and the
``policy`` controller that runs what was learned in any Tether run.

The user's door is ``tether.envs`` (services/tether/envs.py). The modules:

* ``observation``: the fixed-size encoding of one agent's reading, one code for the
  environment and the controller (NumPy only);
* ``actions``: the action bounds per dynamics and the one clip both apply;
* ``mlp``: the NumPy MLP (``save_mlp``, row by row the same bits whatever the batch),
  ONNX models through onnxruntime, and loading either (``load_policy``);
* ``policy``: the ``policy`` controller (registered in the entry-point group
  ``tether.controllers``; imported by agent processes, so it needs NumPy only);
* ``rewards``: the default reward of each task kind, and terminations;
* ``env``: the PettingZoo ``ParallelEnv`` (needs the ``learn`` extra);
* ``render``: the RGB frame of a state.

This package's ``__init__`` imports nothing, so that an agent process that loads the
controller pays for NumPy alone.
"""
