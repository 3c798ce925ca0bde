"""The agent room: the DecisionSystem, the Policy protocol and the policies."""
