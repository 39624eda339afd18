"""Lock-step simulation: vehicle models, scripted obstacles, scenarios and a closed-loop runner."""
