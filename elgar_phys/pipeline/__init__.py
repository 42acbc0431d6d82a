"""Audio in, checked motion out: one recording or many."""
