"""Training loops: schedules, resumable runs (and, in later issues, distributed set-up)."""
