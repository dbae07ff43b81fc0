-- Extra files of a trial beside its checkpoint and metrics (issue 7): a self-contained HTML
-- replay, a directional-CoT SVG, ... by kind. Written in the same transaction as the result
-- that names them; every address is an uploaded artifact.
CREATE TABLE trial_artifacts (
    trial_id INTEGER NOT NULL REFERENCES trials(id),
    kind     TEXT    NOT NULL,
    sha256   TEXT    NOT NULL REFERENCES artifacts(sha256),
    PRIMARY KEY (trial_id, kind)
);
