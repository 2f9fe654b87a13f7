"""Classic-control environments with gymnasium's ids and exact dynamics."""

from envs.classic.acrobot import Acrobot, AcrobotParams
from envs.classic.cartpole import CartPole, CartPoleParams
from envs.classic.mountain_car import (
    MountainCar,
    MountainCarContinuous,
    MountainCarContinuousParams,
    MountainCarParams,
)
from envs.classic.pendulum import Pendulum, PendulumParams

__all__ = [
    "Acrobot",
    "AcrobotParams",
    "CartPole",
    "CartPoleParams",
    "MountainCar",
    "MountainCarContinuous",
    "MountainCarContinuousParams",
    "MountainCarParams",
    "Pendulum",
    "PendulumParams",
]
