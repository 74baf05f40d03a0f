"""BEV rendering in any agent frame and the visibility map."""
