"""Simulated split of CoQuad-Ref: procedural rooms, quadrupeds and rendering in MuJoCo (to come)."""
