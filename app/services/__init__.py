"""Use-cases shared by the HTTP routes and the workers. They take a Session and never commit:
the caller owns the transaction."""
