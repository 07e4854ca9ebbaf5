"""Learned control: gymnasium environments over the simulator, training, torch policies.

Importing this package is light: ``envs`` needs gymnasium, ``policy`` torch only,
``train``/``export`` stable-baselines3 (training time only).
"""
