"""Safety: the joint-space guard every driver (simulated or real) runs on its commands."""

from cell.core.safety.guard import SafetyGuard

__all__ = ["SafetyGuard"]
