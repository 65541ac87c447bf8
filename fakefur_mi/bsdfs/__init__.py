"""The plugins of fakefur_mi, one per file."""
