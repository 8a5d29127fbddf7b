"""Built-in selector plugins (the user-selection role)."""
