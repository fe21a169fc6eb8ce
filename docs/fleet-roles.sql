-- The office's database roles (docs/fleet.md, "Running the office on a managed PostgreSQL").
-- Run as the office role (the owner of the office tables: the role that ran `station office init`), after init,
-- and again after every `station office init` that upgraded the schema. Idempotent.
--
-- tiltdeck_station: what every station's login role gets. A station can read and lock its own registry row,
-- read its own records (the ingest checks the chain and idempotency against them), and insert records,
-- inspection headlines and quarantine entries: it can never change or delete a record, nor see another
-- station's. The login role of a station is named after its station id:
--     CREATE ROLE "ST-01" LOGIN PASSWORD '...' IN ROLE tiltdeck_station;
-- The office role (owner) bypasses row level security and reads everything (list, export, verify, quality).

DO $$
BEGIN
    CREATE ROLE tiltdeck_station NOLOGIN;
EXCEPTION WHEN duplicate_object THEN
    NULL;
END
$$;

GRANT USAGE ON SCHEMA public TO tiltdeck_station;
REVOKE ALL ON office_stations, office_records, office_quarantine, office_inspections FROM tiltdeck_station;
GRANT SELECT ON office_stations TO tiltdeck_station;
-- the ingest serialises a station's uploads with SELECT ... FOR UPDATE on its registry row, which PostgreSQL
-- allows only with an UPDATE privilege: on the name column, of the station's own row (policy below)
GRANT UPDATE (name) ON office_stations TO tiltdeck_station;
GRANT SELECT, INSERT ON office_records TO tiltdeck_station;
GRANT INSERT ON office_inspections, office_quarantine TO tiltdeck_station;
GRANT USAGE ON SEQUENCE office_quarantine_id_seq TO tiltdeck_station;

ALTER TABLE office_stations ENABLE ROW LEVEL SECURITY;
ALTER TABLE office_records ENABLE ROW LEVEL SECURITY;
ALTER TABLE office_inspections ENABLE ROW LEVEL SECURITY;
ALTER TABLE office_quarantine ENABLE ROW LEVEL SECURITY;

DROP POLICY IF EXISTS station_own_row ON office_stations;
CREATE POLICY station_own_row ON office_stations TO tiltdeck_station
    USING (station_id = current_user) WITH CHECK (station_id = current_user);
DROP POLICY IF EXISTS station_own_records ON office_records;
CREATE POLICY station_own_records ON office_records TO tiltdeck_station
    USING (station_id = current_user) WITH CHECK (station_id = current_user);
DROP POLICY IF EXISTS station_own_inspections ON office_inspections;
CREATE POLICY station_own_inspections ON office_inspections TO tiltdeck_station
    USING (station_id = current_user) WITH CHECK (station_id = current_user);
DROP POLICY IF EXISTS station_own_quarantine ON office_quarantine;
CREATE POLICY station_own_quarantine ON office_quarantine TO tiltdeck_station
    USING (station_id = current_user) WITH CHECK (station_id = current_user);
