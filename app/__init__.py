"""FlowRoute: energy-efficient vessel routing in ocean currents learned by reinforcement learning."""

__version__ = "0.1.0"
