# Written for the corpus in the layout of the 2021 organizers' R example (not its code): start.sh
# runs `exec Rscript controller.R`, which serves the 2021 protocol with rzmq and answers zeros.
library(rzmq)
library(jsonlite)

context <- init.context()
socket <- init.socket(context, "ZMQ_REP")
bind.socket(socket, "ipc://socket")
cat("R-EXAMPLE-READY", R.version.string, "\n")
repeat {
    request <- fromJSON(rawToChar(receive.socket(socket, unserialize = FALSE)))
    control <- rep(0, request$d_control)
    send.socket(socket, charToRaw(toJSON(control)), serialize = FALSE)
}
