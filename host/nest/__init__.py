"""The nest server: pheromone waypoints, read-once tags and telemetry in SQLite, over HTTP/JSON.

Importing this package is cheap (no web framework); host.nest.app builds the FastAPI app.
"""
