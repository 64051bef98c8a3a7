"""Workers: claim jobs from the database queue, train on Ray, report progress, store results."""
