#!/bin/bash
cd "$(dirname "$0")"
python wrapcontroller.py
