# rzmq: the functions of the CRAN package rzmq that 2021 R controllers use, on top of pbdZMQ
# (Debian's r-cran-pbdzmq). Written for lbd-eval's R runner image, so that a controller's
#   library(rzmq); context <- init.context(); socket <- init.socket(context, "ZMQ_REP")
#   bind.socket(socket, "ipc://socket"); msg <- receive.socket(socket, unserialize = FALSE)
#   send.socket(socket, charToRaw(json), serialize = FALSE)
# runs unchanged. Same names, arguments and results as rzmq for these functions.

.socket_types <- c(
    ZMQ_PAIR = 0L, ZMQ_PUB = 1L, ZMQ_SUB = 2L, ZMQ_REQ = 3L, ZMQ_REP = 4L, ZMQ_DEALER = 5L,
    ZMQ_ROUTER = 6L, ZMQ_PULL = 7L, ZMQ_PUSH = 8L, ZMQ_XPUB = 9L, ZMQ_XSUB = 10L,
    ZMQ_XREQ = 5L, ZMQ_XREP = 6L
)
# pbdZMQ's error handling: report through our return values, as rzmq does
.quiet <- list(warning.at.error = FALSE, stop.at.error = FALSE, check.eintr = FALSE)
.ZMQ_RCVMORE <- 13L
.ZMQ_SNDMORE <- 2L
.ZMQ_POLLIN <- 1L

zmq.version <- function() {
    as.character(pbdZMQ::zmq.version())
}

init.context <- function(threads = 1L) {
    pbdZMQ::zmq.ctx.new()
}

init.socket <- function(context, socket.type) {
    type <- .socket_types[toupper(as.character(socket.type))]
    if (length(type) != 1L || is.na(type)) {
        stop("unknown socket type: ", socket.type)
    }
    pbdZMQ::zmq.socket(context, type = unname(type))
}

bind.socket <- function(socket, address) {
    ret <- pbdZMQ::zmq.bind(socket, address, MC = .quiet)
    invisible(isTRUE(as.integer(ret) == 0L))
}

connect.socket <- function(socket, address) {
    ret <- pbdZMQ::zmq.connect(socket, address, MC = .quiet)
    invisible(isTRUE(as.integer(ret) == 0L))
}

disconnect.socket <- function(socket, address) {
    ret <- pbdZMQ::zmq.disconnect(socket, address, MC = .quiet)
    invisible(isTRUE(as.integer(ret) == 0L))
}

send.socket <- function(socket, data, send.more = FALSE, serialize = TRUE) {
    if (serialize) {
        data <- serialize(data, NULL)
    } else if (is.character(data)) {
        data <- charToRaw(paste(data, collapse = ""))
    } else if (!is.raw(data)) {
        stop("send.socket with serialize = FALSE needs a raw vector")
    }
    flags <- if (isTRUE(send.more)) .ZMQ_SNDMORE else 0L
    ret <- pbdZMQ::zmq.msg.send(data, socket, flags = flags, serialize = FALSE)
    invisible(isTRUE(as.integer(ret) >= 0L))
}

send.raw.string <- function(socket, data, send.more = FALSE) {
    send.socket(socket, charToRaw(as.character(data)), send.more = send.more, serialize = FALSE)
}

send.null.msg <- function(socket, send.more = FALSE) {
    send.socket(socket, raw(0L), send.more = send.more, serialize = FALSE)
}

receive.socket <- function(socket, unserialize = TRUE, dont.wait = FALSE) {
    if (isTRUE(dont.wait) && !.readable(socket)) {
        return(NULL)  # nothing waiting, as rzmq
    }
    msg <- pbdZMQ::zmq.msg.recv(socket, flags = 0L, unserialize = FALSE)
    if (!is.raw(msg)) {
        return(NULL)
    }
    if (isTRUE(unserialize)) unserialize(msg) else msg
}

.readable <- function(socket) {
    ready <- pbdZMQ::zmq.poll(list(socket), .ZMQ_POLLIN, timeout = 0L, MC = .quiet)
    isTRUE(as.integer(ready) > 0L) &&
        bitwAnd(as.integer(pbdZMQ::zmq.poll.get.revents(1L)), .ZMQ_POLLIN) != 0L
}

receive.string <- function(socket) {
    msg <- receive.socket(socket, unserialize = FALSE)
    if (is.null(msg)) NULL else rawToChar(msg)
}

receive.null.msg <- function(socket) {
    msg <- receive.socket(socket, unserialize = FALSE)
    !is.null(msg) && length(msg) == 0L
}

get.rcvmore <- function(socket) {
    value <- integer(1L)  # a fresh object: pbdZMQ writes the option into it
    value <- pbdZMQ::zmq.getsockopt(socket, .ZMQ_RCVMORE, value, MC = .quiet)
    isTRUE(as.integer(value) == 1L)
}
