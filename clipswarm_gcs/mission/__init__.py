"""Mission records (written while flying) and their replay."""
