"""File plumbing under every other package: atomic writes (atomic), a folder's lock (lock), OSErrors as one
OutputError (writing), a file's sha256 (digest) and the regular-file check (regular). Imports nothing from
labelgen but labelgen.errors."""
