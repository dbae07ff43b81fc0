-- A trial's newest uploaded training checkpoint and the iterations each attempt computed
-- (JSON: skate_coordinator::api::ResumePoint), so that the next lease resumes the training
-- instead of starting over. Cleared (and its artifacts released) when the trial succeeds.
ALTER TABLE trials ADD COLUMN resume_json TEXT;
CREATE INDEX trials_resume ON trials (id) WHERE resume_json IS NOT NULL;
