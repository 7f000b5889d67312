"""Pure numerics of the competitions: CHEM reaction networks, ROBO arms, their losses, the bundle loader."""
