-- The lease claim inserts its lease row in the same call as the claiming UPDATE and finds the
-- claimed trial by its (unique, freshly issued) lease id.
CREATE INDEX trials_lease ON trials (lease_id);
