"""The compose stack's container images, built offline from Debian packages and PyPI wheels.

:mod:`server.stack_images.recipes` says what each image is made from and identifies it by a content
hash of those inputs; :mod:`server.stack_images.docker_build` runs a recipe only when no image
carries that hash, and prunes old ones. ``lbd images`` (:mod:`server.cli.images`) is the command.
"""
