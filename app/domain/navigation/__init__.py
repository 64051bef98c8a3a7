"""The navigation model of SPEC section 1: vessel, effort, obstacles, rewards, environment."""
