"""The trained artefacts shipped with fourrrr (package data, see :mod:`fourrrr.io.shipped`): the
embedded robot's residual MLP, its RL policy and the learning curve. The repository's top-level
``models/`` is a link to this folder, where training writes by default."""
