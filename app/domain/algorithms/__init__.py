"""The paper's learners (sarsa, qlearning, dqn, dueling_dqn) and the full-knowledge planner."""
