"""MPSO (the paper's modified particle swarm) and the fitness functions it minimises."""
