"""Server-rendered pages: leaderboard, submission pages with plots, organizer and participant pages."""
