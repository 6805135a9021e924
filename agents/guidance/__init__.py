"""Guidance layer: desired velocity fields turned into (speed, yaw-rate) commands."""
from agents.guidance.params import LAWS, GuidanceParams, Limits
from agents.guidance.laws import GuidanceInput, GuidanceOutput, guidance_step

__all__ = ["LAWS", "GuidanceParams", "Limits", "GuidanceInput", "GuidanceOutput", "guidance_step"]
