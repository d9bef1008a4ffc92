"""Drive logs (``replay.logs``), replay simulation (``replay.sim``) and atomic output writes."""
