"""HTTP only: routes, dependencies, and the one place errors become status codes."""
