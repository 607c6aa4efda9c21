# Lightning Trainer: its settings are gmnn.config.sections.TrainerConfig's defaults (max 16
# epochs, gradient clipping at 1.0, 32-bit); set any of them here or on the command line.
# The other trainer options (cpu, ddp, fast) extend this one.
{}
