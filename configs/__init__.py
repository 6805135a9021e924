"""The scenario files in this folder and their schema (scenario.py): what every process and tool loads."""
