"""Small shared helpers: atomic file writes, environment reports, logging set-up."""
