"""The upload form takes a CHEM zip made the way the 2021 notebook made it, and the result has the
CSV's score to the last bit (the form calls the same service as the API)."""

from __future__ import annotations

import io
import zipfile

from conftest import AJOO, Site, csrf_of, valid_page


def notebook_zip(csv: bytes) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, mode="w") as archive:
        archive.writestr("submission.csv", csv)
    return buffer.getvalue()


def form_upload(site: Site, user: str, name: str, data: bytes) -> int:
    browser = site.client(user)
    page = valid_page(browser.get("/me"))
    assert 'accept=".csv,.zip,text/csv,application/zip"' in page
    assert "a CHEM control CSV, or a zip holding one" in page
    response = browser.post(
        "/me/tracks/chem/phases/validation/submissions",
        data={"csrf": csrf_of(page)},
        files={"file": (name, data, "application/zip" if name.endswith(".zip") else "text/csv")},
    )
    assert response.status_code == 303, response.text[:2000]
    return int(response.headers["location"].rsplit("/", 1)[1])


def test_a_chem_zip_uploaded_through_the_form_scores_like_its_csv(site: Site) -> None:
    zipped = form_upload(site, "alice", "submission.zip", notebook_zip(AJOO.read_bytes()))
    plain = form_upload(site, "bob", "submission.csv", AJOO.read_bytes())
    assert site.run_queue() == 2
    api = site.api()
    got = {
        sid: api.get(
            f"/api/v1/submissions/{sid}", headers={"Authorization": f"Bearer {site.tokens[who]}"}
        ).json()
        for sid, who in ((zipped, "alice"), (plain, "bob"))
    }
    assert got[zipped]["verdict"] == "scored", got[zipped]["message"]
    assert got[zipped]["score"] == got[plain]["score"]
    page = valid_page(site.client("alice").get(f"/submissions/{zipped}"))
    assert "submission.zip" in page
