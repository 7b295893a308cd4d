"""The REST routers, one per resource (HTTP only)."""
