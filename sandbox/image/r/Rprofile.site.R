# R_HOME/etc/Rprofile.site of the lbd-eval R runner image (lbd runner build --profile r).
#
# The image has no shell, so nothing may call system(): base R's Sys.which() does (it runs
# `which` through /bin/sh), and the utils package calls it while loading, which would make every
# library() fail. This replaces Sys.which() with a search of PATH in R itself, before the
# default packages load.
local({
    which <- function(names) {
        dirs <- strsplit(Sys.getenv("PATH"), ":", fixed = TRUE)[[1L]]
        found <- vapply(names, function(name) {
            if (is.na(name)) return(NA_character_)
            if (grepl("/", name, fixed = TRUE)) {
                return(if (file.access(name, 1L) == 0L && !dir.exists(name)) name else "")
            }
            for (dir in dirs[nzchar(dirs)]) {
                path <- file.path(dir, name)
                if (file.access(path, 1L) == 0L && !dir.exists(path)) return(path)
            }
            ""
        }, character(1L), USE.NAMES = FALSE)
        names(found) <- names
        found
    }
    base <- baseenv()
    unlockBinding("Sys.which", base)
    assign("Sys.which", which, envir = base)
    lockBinding("Sys.which", base)
})
