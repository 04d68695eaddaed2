"""Optional adapters for people: plots, stills and video, the meshcat viewer, a Gymnasium
environment. The stages above never import them."""
