"""What every layer shares: atomic files, the one door for user files, caches, config
(de)serialisation, logging, thread counts and pitch arithmetic.
"""
