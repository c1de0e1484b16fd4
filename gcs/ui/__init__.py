"""The operator's terminal screen: a pure render of snapshots and a short Live loop."""
