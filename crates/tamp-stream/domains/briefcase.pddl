; Briefcase world (Pednault's ADL example): objects inside the briefcase move with it.
; Exercises conditional effects under a universal quantifier, universal and disjunctive
; preconditions and implications.
(define (domain briefcase)
  (:requirements :adl)
  (:types portable location)
  (:predicates (at-b ?l - location) (at ?o - portable ?l - location) (in ?o - portable) (done))
  (:action move
    :parameters (?from ?to - location)
    :precondition (and (at-b ?from) (not (= ?from ?to)))
    :effect (and (at-b ?to) (not (at-b ?from))
                 (forall (?o - portable)
                   (when (in ?o) (and (at ?o ?to) (not (at ?o ?from)))))))
  (:action put-in
    :parameters (?o - portable ?l - location)
    :precondition (and (not (in ?o)) (at ?o ?l) (at-b ?l))
    :effect (in ?o))
  (:action take-out
    :parameters (?o - portable)
    :precondition (in ?o)
    :effect (not (in ?o)))
  ; Closing the day: only at home, with the briefcase empty or everything in it at home.
  (:action finish
    :parameters (?home - location)
    :precondition (and (at-b ?home)
                       (or (forall (?o - portable) (not (in ?o)))
                           (forall (?o - portable) (imply (in ?o) (at ?o ?home)))))
    :effect (done)))
