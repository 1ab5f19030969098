"""The team supervisor: coverage aggregation, mode scheduling, deployment planning, team exchange."""
