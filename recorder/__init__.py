"""The recorder: every message of a run into an MCAP file, in segments across restarts."""
