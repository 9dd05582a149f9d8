"""Configuration analysis: contact networks, Z and rattlers, rigidity, nonaffine fields, pictures."""
