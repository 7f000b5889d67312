"""An evaluation's plots: inputs built from its stored rows and the bundle (:mod:`.data`), the
set a submission page shows (:mod:`.page_set`), rendered by the worker when the result is
recorded and kept in the database (:mod:`.stored`), so no page view draws a figure."""
