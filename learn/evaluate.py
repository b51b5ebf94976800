"""placeholder"""
from dataclasses import dataclass


@dataclass
class EvalArgs:
    policy: str = "learn/policies/service.npz"
    """the learned (DR) policy"""
