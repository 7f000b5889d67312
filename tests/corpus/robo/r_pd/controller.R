# A proportional-derivative law on the end effector, in R (its twin in Python: ../python_pd).
# u_i = 0.37 * e[i mod 2] - 0.043 * v[i mod 2], e = target - position, v = the end effector's
# velocity (the first two entries of the second half of the observation). Gains with few digits:
# toJSON(digits = NA) prints 15 significant digits, Python 17; the harness rounds both to 6
# decimals, which agree unless a value sits on a rounding tie (0.5 * e would, always).
library(rzmq)
library(jsonlite)

context <- init.context()
socket <- init.socket(context, "ZMQ_REP")
bind.socket(socket, "ipc://socket")
repeat {
    request <- fromJSON(rawToChar(receive.socket(socket, unserialize = FALSE)))
    state <- request$state
    half <- length(state) / 2
    error <- request$target - request$position
    velocity <- state[(half + 1):(half + 2)]
    which <- ((seq_len(request$d_control) - 1) %% 2) + 1
    control <- 0.37 * error[which] - 0.043 * velocity[which]
    send.socket(socket, charToRaw(toJSON(control, digits = NA)), serialize = FALSE)
}
