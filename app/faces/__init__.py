"""What both faces share: the JSON API (app/api) and the HTML console (app/web).

Neither face imports the other; what they both need lives here:

- :mod:`app.faces.security`: who is asking (a bearer token or a session cookie), whether they
  may do it (roles and scopes, the CSRF token), as FastAPI dependencies; bounded inputs; the
  sign-in throttle and hashing budget; streams that end with their session.
- :mod:`app.faces.downloads`: a CSV export as an HTTP download.
- :mod:`app.faces.errors`: the error handler: app/errors.py's tree mapped to HTTP statuses in
  one table, and every error answered as JSON.
"""
