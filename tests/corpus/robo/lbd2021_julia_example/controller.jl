# Written for the corpus in the layout of the 2021 organizers' Julia example (not its code).
using ZMQ, JSON
context = Context()
socket = Socket(context, REP)
bind(socket, "ipc://socket")
while true
    request = JSON.parse(String(recv(socket)))
    send(socket, JSON.json(zeros(request["d_control"])))
end
