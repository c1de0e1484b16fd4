"""Run logs: MCAP files with JSON messages and jsonschema schemas, written off the loop."""
