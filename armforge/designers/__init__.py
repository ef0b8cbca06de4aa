"""Designers: the facade (`armforge.designers.facade.design`), policy-guided and exact search, link
fitting and the baselines.

This package's own names are torch-free (importing `armforge.designers` loads no learner): how a
policy designs (`PolicySpec`, `DESIGN_MODES`), the default designer per catalog, and the shipped
policies. `design` itself is in `armforge.designers.facade`.
"""

from armforge.designers.shipped import resolve_policy, shipped_policies, shipped_policy_path
from armforge.designers.spec import (
    DEFAULT_DESIGNERS,
    DESIGN_MODES,
    PLAIN_GOAL_DESIGNERS,
    DesignMode,
    PolicySpec,
    default_designer,
    plain_goal,
)

__all__ = [
    "DEFAULT_DESIGNERS",
    "DESIGN_MODES",
    "PLAIN_GOAL_DESIGNERS",
    "DesignMode",
    "PolicySpec",
    "default_designer",
    "plain_goal",
    "resolve_policy",
    "shipped_policies",
    "shipped_policy_path",
]
