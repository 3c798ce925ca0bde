"""`showharness view`: an episode, or the episodes of a run, in the browser,
read-only (content.py: what the page shows; server.py: the routes)."""
