"""Pictures of what lidarloc sees (`lidarloc plot`); matplotlib is imported by `draw` only."""
