"""Built-in states (package data): vibsand outputs whose final states scenes and commands can
name without a file (``vibsand.io.states.load_state("radial-oscillon")``). Made by
scripts/make_states.py."""
