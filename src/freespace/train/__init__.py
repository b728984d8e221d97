"""Training loops: schedules, resumable runs and data-parallel set-up (torchrun)."""
