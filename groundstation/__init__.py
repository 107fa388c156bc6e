"""groundstation: the user's side of the link (helix missions, flight scripts, Rerun logs)."""
