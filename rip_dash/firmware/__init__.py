"""Firmware export: the complete controller as C99 and an Arduino sketch, its reference and build helpers."""
