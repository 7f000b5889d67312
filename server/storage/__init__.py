"""Where uploaded bytes live: a content-addressed blob store on disk."""
