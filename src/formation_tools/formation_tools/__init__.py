"""Command-line tools, recording and analysis for the UAV formation."""
