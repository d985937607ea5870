"""gpmtree"""
