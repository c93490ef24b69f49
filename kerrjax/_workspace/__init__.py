"""Hand workspaces (paper section 3)."""
