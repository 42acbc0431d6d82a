"""What every layer shares: errors' cousins, atomic files, the input door, caches, logging, pitch arithmetic."""
