"""The ground station's online core, one per vehicle (sans-IO): clock, link statistics,
command receipts, supervisor and snapshots around the controller."""
