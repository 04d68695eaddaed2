"""Optional adapters for people.

Plots, stills and video, the meshcat viewer, a Gymnasium environment. The stages below them
never import them.
"""
