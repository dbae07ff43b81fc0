-- The last moment the coordinator was known to run: stamped at start and on every writer tick
-- (200 ms). At start, running leases are extended by the measured downtime (now - alive_ms),
-- never by a fresh lease length, so a coordinator that restarts more often than its leases last
-- still expires a dead worker's lease within one lease length of that worker's last heartbeat.
CREATE TABLE coordinator_clock (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    alive_ms INTEGER NOT NULL
);
