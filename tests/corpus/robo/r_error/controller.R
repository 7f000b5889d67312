# An R controller with a bug: it fails with an R error on the fourth request.
library(rzmq)
library(jsonlite)

context <- init.context()
socket <- init.socket(context, "ZMQ_REP")
bind.socket(socket, "ipc://socket")
step <- 0
repeat {
    request <- fromJSON(rawToChar(receive.socket(socket, unserialize = FALSE)))
    if (step == 3) stop("participant bug in R: subscript out of bounds at step 3")
    send.socket(socket, charToRaw(toJSON(rep(0, request$d_control))), serialize = FALSE)
    step <- step + 1
}
