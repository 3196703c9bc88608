"""The live dashboard: a viser web app plotting energies, drift, positions,
forces and network state from the session's telemetry, with controls. Read-only
except for the controls it explicitly sends, each on its own key.
"""
