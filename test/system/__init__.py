"""System tests: whole loops, bringup, experiments, faults and packaging."""
