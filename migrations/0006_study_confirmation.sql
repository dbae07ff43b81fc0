-- A study's confirmation phase once started (JSON: skate_api::wire::Confirmation: the designs
-- it retrains with more seeds, their trials, when it started); NULL before. A study starts it
-- at most once: by its config's [confirmation] table when its trial budget is spent, or by an
-- admin's POST /v1/studies/{id}/confirm.
ALTER TABLE studies ADD COLUMN confirmation_json TEXT;
