"""Collection under a time budget, LbW sample extraction, the dataset store and torch datasets."""
